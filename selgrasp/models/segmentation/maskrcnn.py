"""Mask R-CNN (torchvision) for the six printed objects, small enough to ship: a MobileNetV3-Large backbone with
a 128-channel FPN (strides 8-32), 512-wide box head; trained from scratch on ``selgrasp make-dataset`` folders
(COCO json + PNGs), SGD as in the paper. Needs the ``torch`` extra.

    model = build_model()
    train_segmenter(model, "data/seg", steps=20_000, checkpoints="checkpoints/seg")
    segmenter = MaskRCNNSegmenter(model)          # a Segmenter: (rgb, depth, K) -> Instances
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from importlib import resources
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from torch import nn
from torchvision.models import mobilenet_v3_large
from torchvision.models.detection import MaskRCNN
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.backbone_utils import BackboneWithFPN
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
from torchvision.models.detection.mask_rcnn import MaskRCNNHeads, MaskRCNNPredictor
from torchvision.ops import MultiScaleRoIAlign
from torchvision.transforms import v2

from ...names import OBJECT_NAMES
from ...run_folders import locking
from .coco import decode_rle, split_path
from .protocol import Instances, instances_from_masks, select_by_name

log = logging.getLogger(__name__)
CLASSES = OBJECT_NAMES  # label k + 1 is CLASSES[k]; 0 is the background


@dataclasses.dataclass(frozen=True)
class SegmenterTrainConfig:
    """SGD with the paper's momentum and weight decay and its lr per image (0.0025 at batch 2), scaled
    linearly to ``batch`` images per step, raised linearly over the first ``warmup`` steps (training from
    scratch) and divided by 10 at the ``decay_at`` fractions of ``steps`` (the paper: epochs 17 and 23 of 26);
    ``workers`` data-loading processes; ``checkpoint_every`` steps."""

    steps: int = 20_000
    batch: int = 4
    lr_per_image: float = 0.0025 / 2
    warmup: int = 500
    momentum: float = 0.9
    weight_decay: float = 1e-4
    decay_at: tuple[float, ...] = (0.65, 0.88)
    checkpoint_every: int = 500
    workers: int = 0
    seed: int = 0


def build_model(fpn_channels: int = 128, box_features: int = 512, mask_size: int = 56) -> MaskRCNN:
    """An untrained model for ``CLASSES`` (7.9 M parameters, 16 MB in fp16); images 480-640 px; masks predicted
    on a ``mask_size`` px square per box (torchvision's default 28 leaves ~3 px steps on a 100 px object; the
    mask head's weights do not depend on it)."""
    features = mobilenet_v3_large(weights=None, norm_layer=nn.BatchNorm2d).features
    stages = [0] + [i for i, block in enumerate(features) if getattr(block, "_is_cn", False)] + [len(features) - 1]
    picked = stages[-3:]  # strides 8, 16, 32
    backbone = BackboneWithFPN(features, {str(i): str(k) for k, i in enumerate(picked)},
                               [features[i].out_channels for i in picked], fpn_channels)
    levels = [str(k) for k in range(len(picked))]
    anchors = AnchorGenerator(((32,), (64,), (128,), (256,)), ((0.5, 1.0, 2.0),) * 4)  # + the FPN's pool level
    return MaskRCNN(
        backbone, num_classes=None, min_size=480, max_size=640, rpn_anchor_generator=anchors,
        box_roi_pool=MultiScaleRoIAlign(levels, 7, 2),
        box_head=TwoMLPHead(fpn_channels * 7 * 7, box_features),
        box_predictor=FastRCNNPredictor(box_features, len(CLASSES) + 1),
        mask_roi_pool=MultiScaleRoIAlign(levels, mask_size // 2, 2),
        mask_head=MaskRCNNHeads(fpn_channels, [fpn_channels] * 4, 1),
        mask_predictor=MaskRCNNPredictor(fpn_channels, fpn_channels, len(CLASSES) + 1))


class CocoFolder(torch.utils.data.Dataset):
    """A ``make-dataset`` split (``root/<split>.json``) as (image (3, H, W) float in [0, 1], target) pairs; the
    target has ``boxes (N, 4)`` x0 y0 x1 y1 px, ``labels (N,)``, ``masks (N, H, W)`` uint8. ``augment``:
    the sim-to-real augmentation (random backgrounds behind the objects' masks, colour jitter, blur, sensor
    noise, horizontal flips)."""

    def __init__(self, root, split: str = "train", augment: bool = False):
        self.root, self.augment = Path(root), augment
        coco = json.loads(split_path(root, split).read_text())
        names = {c["id"]: c["name"] for c in coco["categories"]}
        if unknown := set(names.values()) - set(CLASSES):
            raise ValueError(f"data: categories {sorted(unknown)} are not the model's classes {list(CLASSES)}")
        self.images = coco["images"]
        self.annotations = {im["id"]: [] for im in self.images}
        for a in coco["annotations"]:
            self.annotations[a["image_id"]].append(
                (CLASSES.index(names[a["category_id"]]) + 1, decode_rle(a["segmentation"])))
        self.jitter = v2.Compose([v2.ColorJitter(0.4, 0.4, 0.4, 0.05), v2.RandomApply([v2.GaussianBlur(5)], 0.3)])

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, index: int):
        info = self.images[index]
        image = torch.from_numpy(np.array(Image.open(self.root / info["file_name"]).convert("RGB"))).permute(2, 0, 1)
        labels, masks = zip(*self.annotations[info["id"]], strict=True)
        masks = torch.from_numpy(np.stack(masks).astype(np.uint8))
        image = image.float() / 255
        if self.augment:
            if torch.rand(()) < BACKGROUND_PROBABILITY:
                image = torch.where(masks.any(dim=0, keepdim=True).bool(), image, _random_background(image.shape))
            image = self.jitter(image)
            image = (image + 0.02 * torch.rand(()) * torch.randn_like(image)).clamp(0, 1)
            if torch.rand(()) < 0.5:
                image, masks = image.flip(-1), masks.flip(-1)
        return image, {"boxes": _boxes(masks), "labels": torch.tensor(labels, dtype=torch.int64), "masks": masks}


BACKGROUND_PROBABILITY = 0.2


def _random_background(shape) -> torch.Tensor:
    """A (3, H, W) image in [0, 1]: a random colour with smooth blotches and fine grain (the paper pasted its
    objects onto real backgrounds; these stand in for backgrounds the renders never show)."""
    _, h, w = shape
    blotches = torch.rand(3, 1 + int(torch.randint(2, 12, ())), 1 + int(torch.randint(2, 12, ())))
    smooth = torch.nn.functional.interpolate(blotches[None], size=(h, w), mode="bilinear", align_corners=False)[0]
    mix = torch.rand(())
    return ((1 - mix) * torch.rand(3, 1, 1) + mix * smooth + 0.05 * torch.randn(3, h, w)).clamp(0, 1)


def _collate(batch):
    return tuple(zip(*batch, strict=True))


def _boxes(masks: torch.Tensor) -> torch.Tensor:
    boxes = []
    for m in masks:
        rows, cols = torch.nonzero(m.any(dim=1)).ravel(), torch.nonzero(m.any(dim=0)).ravel()
        boxes.append([cols[0], rows[0], cols[-1] + 1, rows[-1] + 1])
    return torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4)


@locking("checkpoints", "train-segmenter")
def train_segmenter(model: MaskRCNN, data, config: SegmenterTrainConfig | None = None, checkpoints=None,
                    max_minutes: float | None = None, device: str = "cpu", progress=None) -> list[dict]:
    """Train ``model`` in place on ``data``'s train split; resumes from ``checkpoints/latest.pt`` (written every
    ``config.checkpoint_every`` steps and at the end). Returns the log: one dict per step (step, seconds since
    this call started, loss, lr and the model's losses)."""
    c = config or SegmenterTrainConfig()
    torch.manual_seed(c.seed)
    dataset = CocoFolder(data, "train", augment=True)
    loader = torch.utils.data.DataLoader(dataset, batch_size=c.batch, shuffle=True, drop_last=len(dataset) > c.batch,
                                         collate_fn=_collate, num_workers=c.workers, persistent_workers=c.workers > 0,
                                         pin_memory=str(device).startswith("cuda"))
    model.to(device).train()
    optimiser = torch.optim.SGD(model.parameters(), lr=c.lr_per_image * c.batch, momentum=c.momentum,
                                weight_decay=c.weight_decay)
    milestones = [int(f * c.steps) for f in c.decay_at]
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimiser, lambda k: min(1.0, (k + 1) / max(c.warmup, 1)) * 0.1 ** sum(k >= m for m in milestones))
    step, history = 0, []
    latest = None if checkpoints is None else Path(checkpoints) / "latest.pt"
    if latest is not None and latest.is_file():
        state = torch.load(latest, map_location=device)
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        schedule.load_state_dict(state["schedule"])
        step, history = state["step"], state["history"]
        log.info("resumed from %s at step %d", latest, step)
    start = time.monotonic()
    while step < c.steps:
        for images, targets in loader:
            images = [x.to(device, non_blocking=True) for x in images]
            targets = [{k: v.to(device, non_blocking=True) for k, v in t.items()} for t in targets]
            losses = model(images, targets)
            total = sum(losses.values())
            optimiser.zero_grad()
            total.backward()
            optimiser.step()
            schedule.step()
            step += 1
            history.append({"step": step, "seconds": time.monotonic() - start, "loss": total.item(),
                            "lr": schedule.get_last_lr()[0], **{k: v.item() for k, v in losses.items()}})
            if progress:
                progress(history[-1])
            out_of_time = max_minutes is not None and time.monotonic() - start > 60 * max_minutes
            if latest is not None and (step % c.checkpoint_every == 0 or step == c.steps or out_of_time):
                latest.parent.mkdir(parents=True, exist_ok=True)
                torch.save({"model": model.state_dict(), "optimiser": optimiser.state_dict(),
                            "schedule": schedule.state_dict(), "step": step, "history": history}, latest)
            if step == c.steps or out_of_time:
                return history
    return history


def save_weights(model: MaskRCNN, path, card: dict) -> None:
    """The weights in fp16 (``path``, torch) and their model card (``path`` with ``.json``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({k: v.half() if v.is_floating_point() else v for k, v in model.state_dict().items()}, path)
    path.with_suffix(".json").write_text(json.dumps(card, indent=1))


def bundled_weights() -> Path:
    """The shipped weights (``selgrasp/assets/models/segmenter.pt``, card beside it as ``.json``)."""
    return Path(str(resources.files("selgrasp") / "assets" / "models" / "segmenter.pt"))


def load_weights(path=None) -> MaskRCNN:
    """A model with the weights of ``save_weights`` (default: the bundled ones)."""
    path = Path(path) if path is not None else bundled_weights()
    if not path.is_file():
        raise FileNotFoundError(f"segmenter weights: {path} not found (train them with selgrasp train-segmenter)")
    model = build_model()
    model.load_state_dict({k: v.float() if v.is_floating_point() else v
                           for k, v in torch.load(path, map_location="cpu").items()})
    return model.eval()


class MaskRCNNSegmenter:
    """A ``Segmenter`` over a trained model: instances scoring at least ``min_score``, masks at 0.5."""

    def __init__(self, model: MaskRCNN, min_score: float = 0.5, device: str = "cpu"):
        self.model, self.min_score, self.device = model.to(device).eval(), min_score, device

    @torch.no_grad()
    def __call__(self, rgb: np.ndarray, depth=None, K=None) -> Instances:
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8 or rgb.size == 0:
            raise ValueError(f"rgb: expected (H, W, 3) uint8 with H, W >= 1, got {rgb.dtype} {rgb.shape}")
        image = torch.as_tensor(np.array(rgb)).permute(2, 0, 1).float().div(255).to(self.device)
        out = self.model([image])[0]
        keep = out["scores"] >= self.min_score
        masks = (out["masks"][keep, 0] > 0.5).cpu().numpy()
        labels = [CLASSES[int(k) - 1] for k in out["labels"][keep]]
        nonempty = masks.any(axis=(1, 2))
        return instances_from_masks(masks[nonempty], np.asarray(labels, dtype=str)[nonempty],
                                    out["scores"][keep].cpu().numpy()[nonempty])

    def find(self, rgb: np.ndarray, name: str) -> np.ndarray:
        """The ``(H, W)`` bool mask of the one instance of class ``name`` in ``rgb``; ValueError (from
        ``select_by_name``) naming what was found when there is none, or several."""
        instances = self(rgb)
        return instances.masks[select_by_name(instances, name, CLASSES, self.min_score)]
