"""The Mask R-CNN segmenter: a tiny CPU run of its training on a rendered dataset, resuming, weights on disk."""

import dataclasses
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs torch (the 'torch' extra)")
pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra) to render the dataset")

from selgrasp.experiments.dataset import write_dataset  # noqa: E402
from selgrasp.models.segmentation.maskrcnn import (  # noqa: E402
    CLASSES,
    CocoFolder,
    MaskRCNNSegmenter,
    SegmenterTrainConfig,
    build_model,
    load_weights,
    save_weights,
    train_segmenter,
)
from selgrasp.sim.camera import Intrinsics  # noqa: E402


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("seg")
    write_dataset(out, per_object=1, seed=5, intrinsics=Intrinsics(width=320, height=240, fx=300, fy=300, cx=160,
                                                                   cy=120))
    return out


def test_the_dataset_reads_as_torchvision_targets(data):
    dataset = CocoFolder(data, "train", augment=True)
    image, target = dataset[0]
    assert image.shape == (3, 240, 320) and 0 <= float(image.min()) and float(image.max()) <= 1
    assert target["masks"].shape == (1, 240, 320) and 1 <= int(target["labels"][0]) <= len(CLASSES)
    x0, y0, x1, y1 = target["boxes"][0].tolist()
    rows, cols = np.nonzero(target["masks"][0].numpy())
    assert (x0, y0, x1, y1) == (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1)
    with pytest.raises(FileNotFoundError, match="make-dataset"):
        CocoFolder(data / "missing")


def test_training_lowers_the_loss_resumes_and_the_weights_round_trip(data, tmp_path):
    torch.manual_seed(0)
    model = build_model()
    config = SegmenterTrainConfig(steps=6, batch=2, lr_per_image=0.005, warmup=1, checkpoint_every=3)
    log = train_segmenter(model, data, config, checkpoints=tmp_path / "ckpt")
    losses = [row["loss"] for row in log]
    assert len(losses) == 6 and np.mean(losses[-2:]) < losses[0]
    resumed = train_segmenter(build_model(), data, dataclasses.replace(config, steps=7), checkpoints=tmp_path / "ckpt")
    assert [row["step"] for row in resumed] == list(range(1, 8))  # steps 1-6 from the checkpoint, then one more
    save_weights(model, tmp_path / "seg.pt", {"steps": 6})
    assert (tmp_path / "seg.pt").stat().st_size < 25e6  # fp16, the size limit for a shipped segmenter
    segmenter = MaskRCNNSegmenter(load_weights(tmp_path / "seg.pt"), min_score=0.0)
    instances = segmenter(np.zeros((240, 320, 3), np.uint8))
    assert instances.masks.shape[1:] == (240, 320) and set(instances.labels) <= set(CLASSES)
    for bad in (np.zeros((240, 320), np.uint8), np.zeros((240, 320, 4), np.uint8), np.zeros((0, 0, 3), np.uint8),
                np.zeros((240, 320, 3), np.float32)):  # no channels, four, an empty image, not 8-bit
        with pytest.raises(ValueError, match="rgb: expected"):
            segmenter(bad)


def test_train_segmenter_command(data, tmp_path):
    from selgrasp.cli import main

    out = tmp_path / "seg.pt"
    assert main(["train-segmenter", "--data", str(data), "--out", str(out), "--steps", "1", "--batch", "2",
                 "--checkpoints", str(tmp_path / "ckpt"), "--device", "cpu"]) == 0
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["steps_done"] == 1 and card["classes"] == list(CLASSES) and load_weights(out) is not None
    assert card["data"] == {"path": str(data), "info": {**card["data"]["info"], "seed": 5, "split": "train"}}
    again = tmp_path / "again.pt"  # from those weights: a fresh schedule, the first card kept in the new one
    assert main(["train-segmenter", "--data", str(data), "--out", str(again), "--steps", "1", "--batch", "2",
                 "--checkpoints", str(tmp_path / "ckpt2"), "--device", "cpu", "--init", str(out)]) == 0
    assert json.loads(again.with_suffix(".json").read_text())["init"] == card
    with pytest.raises(SystemExit, match="make-dataset"):
        main(["train-segmenter", "--data", str(tmp_path / "none"), "--out", str(out)])


def test_coco_ap_is_one_for_the_truth_and_eval_segmenter_writes_the_documented_json(data, tmp_path):
    from selgrasp.cli import main
    from selgrasp.models.segmentation.evaluation import coco_ap
    from selgrasp.models.segmentation.protocol import instances_from_masks

    dataset = CocoFolder(data, "val")
    truth = {}
    for k, info in enumerate(dataset.images):
        _, target = dataset[k]
        truth[info["id"]] = instances_from_masks(target["masks"].numpy().astype(bool),
                                                 [CLASSES[int(i) - 1] for i in target["labels"]], [1.0])
    ap = coco_ap(data, "val", truth)
    assert ap["mask_ap"] == pytest.approx(1.0) and ap["box_ap"] == pytest.approx(1.0)
    assert set(ap["per_class"]) <= set(CLASSES) and all(v == pytest.approx(1.0) for v in ap["per_class"].values())
    shifted = {k: v._replace(masks=np.roll(v.masks, 8, axis=2)) for k, v in truth.items()}
    assert coco_ap(data, "val", shifted)["mask_ap"] < 1.0
    save_weights(build_model(), tmp_path / "seg.pt", {})
    assert main(["eval-segmenter", "--data", str(data), "--weights", str(tmp_path / "seg.pt"), "--min-score", "0",
                 "--out", str(tmp_path / "eval")]) == 0
    written = json.loads((tmp_path / "eval" / "ap.json").read_text())
    assert set(written) >= {"mask_ap", "mask_ap50", "box_ap", "per_class"}
    assert all(0.0 <= written[k] <= 1.0 for k in ("mask_ap", "mask_ap50", "box_ap"))


def test_plan_by_name_reports_what_the_segmenter_found(tmp_path):
    from importlib import resources
    from pathlib import Path

    from selgrasp.cli import main

    example = Path(str(resources.files("selgrasp") / "assets" / "example"))
    save_weights(build_model(), tmp_path / "seg.pt", {})  # untrained: finds nothing above 0.5
    args = ["plan", "--rgb", str(example / "rgb.png"), "--depth", str(example / "depth.png"), "--depth-scale",
            "1000", "--intrinsics", str(example / "intrinsics.json"), "--out", str(tmp_path / "plan"),
            "--segmenter-weights", str(tmp_path / "seg.pt")]
    with pytest.raises(SystemExit, match="expected one of"):
        main([*args, "--target", "teapot"])
    with pytest.raises(SystemExit, match=r"no vase scoring >= 0.5 in the image \(found: "):
        main([*args, "--target", "vase"])
