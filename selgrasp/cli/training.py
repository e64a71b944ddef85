"""The training commands: ``train-segmenter`` and ``eval-segmenter`` (the torch extra), ``train-generator``."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..files import EVAL_FILES
from ..outputs import OutputFolder
from ..run_folders import check_free
from ._common import checked_output, maskrcnn_module, progress_bar


def add_commands(add_command) -> None:
    """The training commands' parsers (``add_command``: the sub-parser factory of ``cli.main``)."""
    for add in (_add_train_segmenter, _add_eval_segmenter, _add_train_generator):
        add(add_command)


def _add_train_segmenter(add_command) -> None:
    seg = add_command("train-segmenter", help="train the Mask R-CNN segmenter on a make-dataset folder (torch)")
    seg.add_argument("--data", required=True, help="make-dataset folder (train.json, images/)")
    seg.add_argument("--out", required=True, help="weights file (.pt; its model card goes beside it as .json)")
    seg.add_argument("--steps", type=int, default=20000)
    seg.add_argument("--batch", type=int, default=4, help="images per step")
    seg.add_argument("--workers", type=int, default=0, help="data-loading processes")
    seg.add_argument("--init", help="start from these weights (an earlier train-segmenter's) instead of scratch")
    seg.add_argument("--checkpoints", default="checkpoints/segmenter", help="resumable checkpoints (git-ignored)")
    seg.add_argument("--max-minutes", type=float, help="stop (with a checkpoint) after this long")
    seg.add_argument("--device", help="torch device (default: cuda when present)")
    seg.set_defaults(run=_train_segmenter)


def _add_eval_segmenter(add_command) -> None:
    seg_eval = add_command("eval-segmenter", help="COCO mask and box AP of a trained segmenter (torch)")
    seg_eval.add_argument("--data", required=True, help="make-dataset folder")
    seg_eval.add_argument("--weights", required=True, help="train-segmenter's weights file")
    seg_eval.add_argument("--split", default="val", help="train or val (default val: never trained on)")
    seg_eval.add_argument("--min-score", type=float, default=0.05, help="detections kept for the AP")
    seg_eval.add_argument("--device", help="torch device (default: cuda when present)")
    seg_eval.add_argument("--out", required=True, help="output folder (ap.json)")
    seg_eval.set_defaults(run=_eval_segmenter)


def _add_train_generator(add_command) -> None:
    trainer = add_command("train-generator", help="train the learned grasp generator on make-grasp-data shards")
    trainer.add_argument("--data", required=True, nargs="+", metavar="DIR",
                         help="folders of object_*.npz shards (make-grasp-data's), trained on together")
    trainer.add_argument("--data-weights", nargs="+", type=float, metavar="W",
                         help="each --data folder's share of the drawn clouds (default: every cloud alike)")
    trainer.add_argument("--steps", type=int, default=20000)
    trainer.add_argument("--clouds", type=int, default=32, help="observations per step")
    trainer.add_argument("--learning-rate", type=float, default=1e-3)
    trainer.add_argument("--seed", type=int, default=0)
    trainer.add_argument("--vae-max-approach", type=float, default=180.0,
                         help="deg: the VAE learns only held grasps approaching this near the view's axis")
    trainer.add_argument("--scene-points", type=int, default=0,
                         help="scene points around the object the model sees with it (0: the object alone; shards "
                         "need scene_points; ignored with --init, whose model decides)")
    trainer.add_argument("--seat-head", action="store_true", help="learn how deep each grasp holds the object too "
                         "(graspnet.seat_depth: learned; added fresh to an --init model without one)")
    trainer.add_argument("--seat-only", action="store_true", help="train the seat head alone (with --seat-head and "
                         "--init: the proposals stay those of the --init weights)")
    trainer.add_argument("--init", help="fine-tune these weights (an earlier train-generator's) instead of scratch")
    trainer.add_argument("--checkpoints", default="checkpoints/graspnet", help="resumable state (git-ignored)")
    trainer.add_argument("--max-minutes", type=float, help="stop (and checkpoint) after this long")
    trainer.add_argument("--out", help="weights file (default: the bundled selgrasp/assets/models/graspnet.eqx)")
    trainer.set_defaults(run=_train_generator)


def _train_segmenter(args) -> int:
    check_free(args.checkpoints, "train-segmenter")
    maskrcnn = maskrcnn_module("train-segmenter")
    import torch
    import torchvision

    from ..models.segmentation.coco import dataset_info

    device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    config = maskrcnn.SegmenterTrainConfig(steps=args.steps, batch=args.batch, workers=args.workers)

    def show(row):
        if row["step"] % 20 == 0 or row["step"] == 1:
            print(f"  step {row['step']}: loss {row['loss']:.3f} (mask {row['loss_mask']:.3f}, box "
                  f"{row['loss_box_reg']:.3f}, class {row['loss_classifier']:.3f})", file=sys.stderr, flush=True)

    try:
        model, init = maskrcnn.build_model(), None
        if args.init is not None:
            model, init = maskrcnn.load_weights(args.init), json.loads(Path(args.init).with_suffix(".json").read_text())
        log = maskrcnn.train_segmenter(model, args.data, config, args.checkpoints, args.max_minutes, device, show)
    except (ValueError, FileNotFoundError) as err:
        raise UsageError(str(err)) from None
    start = "from scratch" if init is None else f"from {Path(args.init).name}"
    card = dict(model=f"selgrasp Mask R-CNN (MobileNetV3-Large FPN 128, box head 512, 56 px masks), {start}",
                init=init, classes=list(maskrcnn.CLASSES),
                data={"path": str(args.data), "info": dataset_info(args.data)}, train=dataclasses.asdict(config),
                steps_done=log[-1]["step"] if log else 0,
                device=torch.cuda.get_device_name() if device == "cuda" else "cpu", date=time.strftime("%Y-%m-%d"),
                versions={"torch": torch.__version__, "torchvision": torchvision.__version__},
                final_train=log[-1] if log else None)
    maskrcnn.save_weights(model, args.out, card)
    print(f"wrote {args.out} ({card['steps_done']} steps) and its model card")
    return 0


def _eval_segmenter(args) -> int:
    output = checked_output(OutputFolder, args.out, outputs=EVAL_FILES)
    maskrcnn = maskrcnn_module("eval-segmenter")
    import torch

    from ..models.segmentation.evaluation import coco_ap, segment_split

    device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    seconds = []

    def timed(rgb):
        start = time.perf_counter()
        found = segmenter(rgb)  # its arrays are on the host: the GPU has finished
        seconds.append(time.perf_counter() - start)
        return found

    try:
        segmenter = maskrcnn.MaskRCNNSegmenter(maskrcnn.load_weights(args.weights), args.min_score, device)
        ap = coco_ap(args.data, args.split, segment_split(timed, args.data, args.split))
    except (ValueError, FileNotFoundError) as err:
        raise UsageError(str(err)) from None
    ap.update(images=len(seconds), seconds_per_image=float(np.median(seconds[1:] or seconds)),
              device=torch.cuda.get_device_name() if device == "cuda" else "cpu")
    with output.writing() as folder:
        (folder / "ap.json").write_text(json.dumps(ap, indent=1))
    out = Path(args.out)
    print(f"mask AP {ap['mask_ap']:.3f} (AP50 {ap['mask_ap50']:.3f}), box AP {ap['box_ap']:.3f}; per class: "
          + ", ".join(f"{k} {v:.3f}" for k, v in ap["per_class"].items())
          + f"; {1000 * ap['seconds_per_image']:.0f} ms per image (median, {ap['device']}); wrote {out / 'ap.json'}")
    return 0


def _train_generator(args) -> int:
    check_free(args.checkpoints, "train-generator")
    import platform

    import jax

    from ..models.graspnet import ModelConfig, bundled_weights, load_weights, save_weights
    from ..models.graspnet.train import TrainConfig, train
    from ..robot.grippers import load_gripper

    cfg = TrainConfig(steps=args.steps, clouds=args.clouds, learning_rate=args.learning_rate, seed=args.seed,
                      vae_max_approach=math.radians(args.vae_max_approach), seat_only=args.seat_only)

    advance = progress_bar(args.steps, "step")

    def show(row, val):
        extra = f"; validation: evaluator {val['evaluator']:.3f} acc {val['accuracy']:.3f} cp " \
                f"{val['control_points']:.3f}" if val else ""
        seat = f" seat {row['seat']:.3f}" if "seat" in row else ""
        advance(f"step {row['step']} ({row['seconds']:.0f} s): cp {row['control_points']:.3f} kl {row['kl']:.2f} "
                f"width {row['width']:.3f}{seat} evaluator {row['evaluator']:.3f} acc {row['accuracy']:.3f}{extra}",
                row["step"] - show.step)
        show.step = row["step"]

    show.step = 0

    init = load_weights(args.init) if args.init else None
    try:
        model, log = train(args.data, load_gripper(), args.checkpoints, cfg,
                           ModelConfig(scene_points=args.scene_points, seat_head=args.seat_head), progress=show,
                           init=init,
                           max_seconds=None if args.max_minutes is None else 60 * args.max_minutes,
                           folder_weights=args.data_weights)
    except ValueError as err:
        raise UsageError(f"train-generator: {err}") from None
    out = Path(args.out) if args.out else bundled_weights()
    steps = log["train"][-1]["step"] if log["train"] else 0
    card = dict(model="selgrasp GraspNet (PointNet++ encoder, conditional VAE, evaluator)",
                data=[str(d) for d in args.data], data_weights=args.data_weights, init=args.init,
                train=dataclasses.asdict(cfg), steps_done=steps,
                device=str(jax.devices()[0].device_kind),
                host=platform.node(), date=time.strftime("%Y-%m-%d"),
                final_train=log["train"][-1] if log["train"] else None,
                final_validation=log["validation"][-1] if log["validation"] else None)
    save_weights(model, out, card)
    Path(args.checkpoints, "log.json").write_text(json.dumps(log))
    print(f"{steps}/{cfg.steps} steps; wrote {out} and {out.with_suffix('.json').name}")
    return 0
