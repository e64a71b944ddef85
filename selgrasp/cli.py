"""Command line: argument parsing and files only; the work is done by the library.

    selgrasp info                                  versions, backends, grippers
    selgrasp check --poses P.npy --points X.npy    which grasps collide (writes a (G,) bool .npy)
    selgrasp plan --rgb C --depth D --intrinsics K.json --depth-scale S --mask M --out DIR
                                                   (or --target-pixel u,v, or --target NAME with weights)
                                                   the 13-stage pipeline on one RGB-D capture
    selgrasp serve [--port 8765] [--image-size 640x480]   a long-running planner: POST /plan, GET /health
    selgrasp example --out DIR                     write the bundled synthetic example scene
    selgrasp demo [--object bar_clamp] [--variant full] the experiment in the simulated printer cell
    selgrasp ablation --objects all --trials 20 --out DIR   the paper's ablation in the cell (resumable)
    selgrasp make-dataset --per-object 150 --out DIR   synthetic segmentation data (COCO)
    selgrasp make-grasp-data --objects 400 --out DIR   labelled grasps on procedural objects (npz shards)
    selgrasp train-generator --data DIR                train the learned generator (resumable)
    selgrasp eval-generator --trials 10 --out DIR      generators compared in simulated trials
    selgrasp train-segmenter --data DIR --out W.pt     train the Mask R-CNN segmenter (resumable; torch)
    selgrasp eval-segmenter --data DIR --weights W.pt --out DIR   its COCO mask and box AP
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import logging
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from . import __version__
from .config import COMBINED_GENERATORS, GRASP_GENERATORS, NAMED_GENERATORS
from .errors import CommandError, UsageError
from .files import DEMO_FILES, EVAL_FILES, EXAMPLE_FILES, PLAN_FILES
from .names import GRIPPER_NAMES, OBJECT_NAMES
from .outputs import OutputFile, OutputFolder
from .run_folders import check_free

# The work's modules (JAX, Warp, trimesh, MuJoCo) are imported in the commands that use them, so that --help and
# argument errors answer at once.


def _load_npy(path: str, what: str) -> np.ndarray:
    if not Path(path).is_file():
        raise UsageError(f"{what}: file not found: {path}")
    try:
        return np.load(path)
    except (ValueError, OSError, EOFError) as err:  # truncated, not .npy, or pickled objects
        raise UsageError(f"{what}: cannot read {path} as a NumPy .npy array: {err}") from None


def _check(args) -> int:
    from .transforms import check_poses_and_points

    out = _output(OutputFile, args.out)
    poses = _load_npy(args.poses, "--poses")
    points = _load_npy(args.points, "--points")
    widths = None if args.widths is None else _load_npy(args.widths, "--widths")
    try:
        check_poses_and_points(poses, points)  # before the kernels' imports (JAX: seconds)
    except (ValueError, TypeError) as err:
        raise UsageError(str(err)) from None
    from .kernels.collision import check_collisions
    from .robot.grippers import load_gripper

    try:
        gripper = load_gripper(args.gripper)
    except (ValueError, FileNotFoundError) as err:
        raise UsageError(f"--gripper: {err}") from None
    start = time.perf_counter()
    try:
        collides = check_collisions(poses, points, gripper, widths, margin=args.margin, backend=args.backend)
    except (ValueError, TypeError) as err:
        raise UsageError(str(err)) from None
    ms = 1e3 * (time.perf_counter() - start)
    with out.writing() as path, open(path, "wb") as file:
        np.save(file, collides)
    print(f"{len(collides)} grasps, {int(collides.sum())} collide, {int((~collides).sum())} free "
          f"({len(points)} points, gripper {gripper.name}, {ms:.1f} ms incl. set-up) -> {args.out}")
    return 0


def _output(kind, path: str, what: str = "--out", **options):
    """``OutputFile`` / ``OutputFolder`` for ``path``, checked before any work (a usage error if unusable)."""
    try:
        return kind(path, what=what, **options)
    except ValueError as err:
        raise UsageError(str(err)) from None


def _int_pair(text: str) -> tuple[int, int]:
    """argparse type: "LOW,HIGH" -> (LOW, HIGH), two integers."""
    try:
        low, high = (int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LOW,HIGH (two integers), got {text!r}") from None
    return low, high


def _maskrcnn(what: str):
    """``selgrasp.models.segmentation.maskrcnn``, or an exit naming the torch extra that ``what`` needs."""
    try:
        from .models.segmentation import maskrcnn
    except ImportError as err:
        raise UsageError(f"{what} needs the torch extra (pip install 'selgrasp[torch]'): {err}") from None
    return maskrcnn


def _plan(args) -> int:
    out = _output(OutputFolder, args.out, outputs=PLAN_FILES)
    if args.server:
        from .client import plan_remote

        return plan_remote(args, out)
    from .plan_inputs import plan_inputs

    try:
        config, observation, state = plan_inputs(args)  # the files and settings checked before JAX loads
        from .planner import Planner

        planner = Planner(config, warm=False)  # one plan: no warm-up
    except (ValueError, FileNotFoundError) as err:
        raise UsageError(str(err)) from None
    from .pipeline.rejections import describe
    from .report import write_outputs

    def progress(stage: str) -> None:
        print(f"  stage {stage}", file=sys.stderr, flush=True)

    print(f"selgrasp plan: {args.rgb} ({observation.depth.shape[1]}x{observation.depth.shape[0]}), "
          f"gripper {config.gripper}", file=sys.stderr)
    result = planner.plan(observation, state, progress=progress)
    with out.writing() as folder:
        written = write_outputs(folder, result, observation, planner.gripper, report=not args.no_report)
    funnel = " -> ".join(f"{name} {int(mask.sum())}" for name, mask in result.stage_masks.items())
    print(f"{result.counts['candidates']} candidates from {result.config.grasp_generator}: {funnel}")
    s = result.support
    detail = f"{100 * s.inlier_share:.0f} % of the scene near the target" if s.source == "estimated" else s.reason
    print(f"support plane: {s.source}" + (f" ({detail})" if detail else ""))
    if result.chosen is None:
        print("no grasp survived every stage (an answer, not an error); the rejected candidates, by reason:")
        for line in describe(result.rejections):
            print(f"  {line}")
    else:
        i = result.chosen
        print(f"chosen grasp {i}: score {result.grasps.scores[i]:.3f}, width {result.grasps.widths[i] * 1e3:.1f} mm"
              + (f", trajectory {result.trajectory.t[-1]:.2f} s" if result.trajectory is not None else ""))
    print(f"total {sum(result.timings_ms.values()):.0f} ms (first run includes compilation); wrote "
          f"{len(written)} files to {args.out}")
    return 0


def _progress(total: int | None, unit: str):
    """A ``progress`` callback for long work: on a terminal a tqdm bar (count, rate, ETA; the latest message
    beside it), elsewhere (a log file) one line per call on stderr. ``total``: the calls to come, if known."""
    if not sys.stderr.isatty():
        return lambda message, steps=1: print(f"  {message}", file=sys.stderr, flush=True)
    from tqdm import tqdm

    bar = tqdm(total=total, unit=unit, file=sys.stderr, dynamic_ncols=True, smoothing=0.1)

    def advance(message, steps: int = 1) -> None:
        bar.set_postfix_str(str(message)[-70:], refresh=False)
        bar.update(steps)
        if total is not None and bar.n >= total:
            bar.close()

    return advance


def _image_size(text: str) -> tuple[int, int]:
    """argparse type: "WxH" -> (W, H) pixels."""
    try:
        width, height = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH in pixels (e.g. 640x480), got {text!r}") from None
    return width, height


def _serve(args) -> int:
    try:
        import fastapi  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError as err:
        raise UsageError(f"serve needs the serve extra (pip install 'selgrasp[serve]'): {err}") from None
    from .config import PipelineConfig
    from .planner import Planner
    from .serve import serve

    try:
        config = PipelineConfig.from_yaml(args.config) if args.config else PipelineConfig()
        planner = Planner(config, args.gripper, args.image_size, warm=False)
        if args.queue < 0 or not args.time_limit > 0:
            raise ValueError(f"--queue: expected >= 0 and --time-limit > 0, got {args.queue} and {args.time_limit}")
    except (ValueError, FileNotFoundError) as err:
        raise UsageError(str(err)) from None
    print(f"selgrasp serve: compiling for {args.image_size[0]}x{args.image_size[1]} frames, gripper "
          f"{planner.config.gripper} ...", file=sys.stderr, flush=True)
    planner.warmup()
    print(f"selgrasp serve: warm in {planner.warmup_s:.1f} s; serving http://{args.host}:{args.port} (POST /plan, "
          "GET /health, GET /config; Ctrl-C stops)", file=sys.stderr, flush=True)
    serve(planner, args.host, args.port, args.queue, args.time_limit)
    return 0


def _example(args) -> int:
    out = _output(OutputFolder, args.out, outputs=EXAMPLE_FILES)
    from .sim.synthetic import write_example

    with out.writing() as folder:
        paths = write_example(folder, seed=args.seed)
    print(f"wrote {', '.join(p.name for p in paths.values())} to {args.out} (depth scale 1000)")
    return 0


def _demo(args) -> int:
    from .report import write_demo_outputs
    from .robot.grippers import load_gripper
    from .sim.demo import run_demo

    def progress(stage: str) -> None:
        print(f"  stage {stage}", file=sys.stderr, flush=True)

    out = _output(OutputFolder, args.out, outputs=DEMO_FILES)
    print(f"selgrasp demo: {args.object}, seed {args.seed}, variant {args.variant}", file=sys.stderr)
    if args.segmentation == "model":
        _maskrcnn("demo --segmentation model")
    try:
        demo = run_demo(args.object, seed=args.seed, variant=args.variant, progress=progress,
                        generator=args.generator, segmentation=args.segmentation)
    except FileNotFoundError as err:  # the segmenter's weights
        raise UsageError(str(err)) from None
    with out.writing() as folder:
        written = write_demo_outputs(folder, demo, load_gripper())
    print(f"segmentation: {demo.segmentation} ({demo.segmentation_ms:.0f} ms)")
    if demo.plan is not None:
        funnel = " -> ".join(f"{name} {int(mask.sum())}" for name, mask in demo.plan.stage_masks.items())
        print(f"{demo.plan.counts['candidates']} candidates: {funnel}")
    print(f"{'success' if demo.success else 'failure'}: {demo.reason}; wrote {len(written)} files to {args.out}")
    return 0


def _make_dataset(args) -> int:
    check_free(args.out, "make-dataset")
    from .sim.dataset import write_dataset

    paths = write_dataset(args.out, per_object=args.per_object, seed=args.seed, val_fraction=args.val_fraction,
                          workers=args.workers, progress=_progress(args.per_object * len(OBJECT_NAMES), "image"))
    print(f"wrote {paths['train']} and {paths['val']} (COCO) and the images under {args.out}/images")
    return 0


def _ablation(args) -> int:
    check_free(args.out, "ablation")
    from .config import yaml_mapping
    from .sim.ablation import run_ablation
    from .sim.objects import OBJECTS

    objects = list(OBJECTS) if args.objects == "all" else args.objects.split(",")
    generators, variants = args.generators.split(","), args.variants.split(",")
    trials = [int(s) for s in args.seeds.split(",")] if args.seeds else args.trials
    total = len(objects) * (len(trials) if args.seeds else trials) * len(generators) * len(variants)

    advance = _progress(None, "trial")  # records already there are resumed, not counted

    def show(record):
        show.count += 1
        advance(f"[{show.count} new, {total} in all] {record['variant']} {record['generator']} {record['object']} "
                f"seed {record['seed']}: {record['reason']}")

    show.count = 0
    try:
        overrides = yaml_mapping(args.config) if args.config else None
        by_generator = run_ablation(objects, trials, args.out, generators, variants, args.workers, show, overrides)
    except (ValueError, FileNotFoundError) as err:
        raise UsageError(str(err)) from None
    for generator, summary in by_generator.items():
        rates = (f"{v} {s['overall']:.2f} ({s['trials']} trials)" for v, s in summary.items())
        print(f"{generator}: " + ", ".join(rates))
    print(f"wrote {args.out}/ablation.json, by_generator.json, ablation.png and records.jsonl")
    return 0


def _make_grasp_data(args) -> int:
    check_free(args.out, "make-grasp-data")
    from .sim.grasp_data import GraspDataConfig, make_grasp_data
    from .sim.procedural import KINDS, LIBRARY_KIND, TABLE_KINDS

    kinds = tuple(k for name in args.kinds.split(",") for k in (KINDS + TABLE_KINDS if name == "all" else (name,))) \
        if args.kinds else None
    try:
        config = GraspDataConfig(views=args.views, grasps=args.grasps, printer=args.printer,
                                 depth_noise=args.depth_noise, clutter=args.clutter, kinds=kinds, bin=args.bin,
                                 shelf=args.shelf)
    except ValueError as err:
        raise UsageError(f"make-grasp-data: {err}") from None
    if LIBRARY_KIND in (kinds or ()):
        from .sim.mesh_library import library_root

        library_root()  # the package is there, before any worker starts
    summary = make_grasp_data(args.out, args.objects, seed=args.seed, config=config, workers=args.workers,
                              progress=_progress(None, "object"))  # shards already there are skipped
    print(f"{args.out}: {summary['objects']} objects, {summary['grasps']} grasps labelled "
          f"({summary['trials']} by trials), {summary['successes']} held; {summary['unseen']} hidden from every view")
    return 0


def _train_segmenter(args) -> int:
    check_free(args.checkpoints, "train-segmenter")
    maskrcnn = _maskrcnn("train-segmenter")
    import torch
    import torchvision

    from .models.segmentation.coco import dataset_info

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
    output = _output(OutputFolder, args.out, outputs=EVAL_FILES)
    maskrcnn = _maskrcnn("eval-segmenter")
    import torch

    from .models.segmentation.evaluation import coco_ap, segment_split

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


def _seat_depth(text: str):
    """``--seat-depth``: a depth in m or the word "learned"."""
    if text == "learned":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a depth in m or 'learned', got {text!r}") from None


def _train_generator(args) -> int:
    check_free(args.checkpoints, "train-generator")
    import platform

    import jax

    from .models.graspnet import ModelConfig, bundled_weights, load_weights, save_weights
    from .models.graspnet.train import TrainConfig, train
    from .robot.grippers import load_gripper

    cfg = TrainConfig(steps=args.steps, clouds=args.clouds, learning_rate=args.learning_rate, seed=args.seed,
                      vae_max_approach=math.radians(args.vae_max_approach), seat_only=args.seat_only)

    advance = _progress(args.steps, "step")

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


def _eval_generator(args) -> int:
    from .sim.eval_generator import EvalConfig, eval_figures, evaluate_generators, held_out_meshes, held_out_objects
    from .sim.objects import OBJECTS, load_object, object_file

    output = _output(OutputFolder, args.out, outputs=EVAL_FILES)
    if sum(map(bool, (args.procedural, args.library, args.objects))) > 1:
        raise UsageError("eval-generator: give one of --objects, --procedural and --library")
    if args.procedural:
        objects = held_out_objects(args.procedural, args.seed)
    elif args.library:
        try:
            objects = held_out_meshes(args.library, args.seed)
        except ValueError as err:
            raise UsageError(f"eval-generator: --{err}") from None
    else:
        paths = [Path(p) for p in args.objects] if args.objects else [object_file(name) for name in OBJECTS]
        if len({p.stem for p in paths}) != len(paths):
            raise UsageError(f"eval-generator: --objects: file stems name the objects and must differ, "
                             f"got {[p.stem for p in paths]}")
        objects = {p.stem: load_object(p) for p in paths}  # a mesh that is not bundled is decomposed (slow)
    config = EvalConfig(scenes=args.trials, seed=args.seed, tested=args.tested, known_grasps=args.known_grasps,
                        setting=args.setting, seat_depth=args.seat_depth)
    summary, scenes = evaluate_generators(objects, args.generators.split(","), config, args.weights, args.workers,
                                          progress=_progress(1 + len(objects) * args.trials, "scene"))
    with output.writing() as folder:
        (folder / "eval.json").write_text(json.dumps(summary, indent=1))
        (folder / "scenes.json").write_text(json.dumps(dict(config=dataclasses.asdict(config), scenes=scenes)))
        eval_figures(summary, scenes, folder)
    out = Path(args.out)
    for name, objects in summary.items():
        rows = ", ".join(f"{o} {m['top1']:.2f}/{m['top10']:.2f}" for o, m in objects.items())
        means = {k: np.mean([m[k] for m in objects.values()]) for k in ("top1", "top10", "coverage",
                                                                        "collision_free", "between")}
        print(f"{name}: top-1/top-10 {rows}; mean " + ", ".join(f"{k} {v:.3f}" for k, v in means.items()))
    print(f"wrote {out}/eval.json, scenes.json and PNGs")
    return 0


def _info(args) -> int:
    from .backend import available_backends

    print(f"selgrasp {__version__}")
    print(f"backends: {', '.join(available_backends())}")
    print(f"grippers: {', '.join(GRIPPER_NAMES)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="selgrasp", description=__doc__.split("\n\n")[0],
                                     epilog="Exit codes: 0 done (no grasp found is an answer, not an error), 1 the "
                                            "work failed, 2 a bad argument, file or setting (refused before work).")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    debug = argparse.ArgumentParser(add_help=False)  # --debug after the command too (kept if given before it)
    debug.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    sub = parser.add_subparsers(dest="command", required=True)
    add_command = functools.partial(sub.add_parser, parents=[debug])
    add_command("info", help="versions, backends and grippers").set_defaults(run=_info)
    check = add_command("check", help="which grasps collide with a point cloud")
    check.add_argument("--poses", required=True, help="(G, 4, 4) T_world_grasp .npy, metres")
    check.add_argument("--points", required=True, help="(N, 3) world-frame points .npy, metres")
    check.add_argument("--widths", help="(G,) openings .npy, metres (default: fully open)")
    check.add_argument("--gripper", default="robotiq_2f140", help=f"one of {', '.join(sorted(GRIPPER_NAMES))} or a "
                       "gripper file (YAML/JSON: selgrasp.robot.gripper_file)")
    check.add_argument("--margin", type=float, default=0.0, help="clearance, metres")
    check.add_argument("--backend", default="auto", choices=["auto", "jax", "warp", "numpy"])
    check.add_argument("--out", default="collides.npy", help="output (G,) bool .npy")
    check.set_defaults(run=_check)

    plan = add_command("plan", help="plan a grasp of the masked object in one RGB-D capture")
    plan.add_argument("--rgb", required=True, help="colour image (PNG/JPG)")
    plan.add_argument("--depth", required=True, help="depth: uint16 PNG (with --depth-scale) or float .npy (m)")
    plan.add_argument("--intrinsics", required=True, help='JSON: {"K": 3x3}, {"fx","fy","cx","cy"} or Open3D')
    plan.add_argument("--depth-scale", type=float, required=True, help="depth units per metre (RealSense: 1000)")
    plan.add_argument("--force", action="store_true", help="plan even where the depth's median is implausible "
                      "for --depth-scale (outside 0.1-5 m: otherwise an error)")
    target = plan.add_mutually_exclusive_group(required=True)
    target.add_argument("--mask", help="target mask PNG (nonzero = target)")
    target.add_argument("--target-pixel", help="u,v: the object at (or nearest) this pixel, found by the weight-free "
                        "segmenter (support planes removed, split at depth jumps)")
    target.add_argument("--target", help="the printed object of this name, found by the trained Mask R-CNN "
                        "(torch extra)")
    plan.add_argument("--segmenter-weights", help="train-segmenter's weights, for --target (default: the bundled)")
    plan.add_argument("--out", required=True, help="output folder")
    plan.add_argument("--seed", type=int, help="random seed (default: the config's, 0)")
    pose = plan.add_mutually_exclusive_group()
    pose.add_argument("--camera-pose", help='JSON 4x4 T_base_camera (bare or under "T_base_camera")')
    pose.add_argument("--joints", help='JSON current UR5 joints, rad (bare or under "q")')
    plan.add_argument("--gripper", help=f"one of {', '.join(sorted(GRIPPER_NAMES))} or a gripper file (YAML/JSON: "
                      "meshes, max_width, tcp_depth, finger_z, units; selgrasp.robot.gripper_file); default: the "
                      "config's (robotiq_2f140)")
    plan.add_argument("--backend", choices=["auto", "jax", "warp", "numpy"], help="collision backend")
    plan.add_argument("--generator", choices=GRASP_GENERATORS, help="stage 9 (default: the config's, auto: "
                      "graspnet+antipodal when a plane file or robot pose gives the support's up-normal, "
                      "antipodal+graspnet when only the estimated plane does, else antipodal; A+B: B only where "
                      "A's grasps give no plan)")
    plan.add_argument("--plane", help="the support plane the hand stays above: auto (estimated from the scene "
                      "under the target; the config's default), none, or a JSON file holding (a, b, c, d) with free "
                      'space a x + b y + c z + d > 0, bare or as {"plane": [a, b, c, d], "frame": "camera" or "base"}')
    plan.add_argument("--config", help="YAML PipelineConfig (see selgrasp.config)")
    plan.add_argument("--no-report", action="store_true", help="write the machine-readable files only (no PNGs "
                      "or report.html: about 2 s less)")
    plan.add_argument("--server", metavar="URL", default=os.environ.get("SELGRASP_SERVER") or None,
                      help="plan on a running selgrasp serve (e.g. http://127.0.0.1:8765; compiled already) and write "
                      "its summary.json, grasps.npz and trajectory.csv (default: $SELGRASP_SERVER, else plan here)")
    plan.set_defaults(run=_plan)

    server = add_command("serve", help="a long-running planner over HTTP: compiled at start, then POST /plan "
                            "(needs the serve extra)")
    server.add_argument("--host", default="127.0.0.1", help="address to listen on (0.0.0.0: every interface)")
    server.add_argument("--port", type=int, default=8765)
    server.add_argument("--config", help="YAML PipelineConfig (see selgrasp.config); requests may override fields")
    server.add_argument("--gripper", help=f"one of {', '.join(sorted(GRIPPER_NAMES))} or a gripper file; default: "
                        "the config's")
    server.add_argument("--image-size", type=_image_size, default=(640, 480), metavar="WxH",
                        help="the frames to come, pixels (others work and compile on first sight)")
    server.add_argument("--queue", type=int, default=4, help="requests that may wait while one plans (then 429)")
    server.add_argument("--time-limit", type=float, default=30.0, help="s from a request's arrival after which its "
                        "plan is cut at the next stage (504)")
    server.set_defaults(run=_serve)

    example = add_command("example", help="write the synthetic example scene selgrasp plan can read")
    example.add_argument("--out", required=True, help="output folder")
    example.add_argument("--seed", type=int, default=0, help="depth-noise seed")
    example.set_defaults(run=_example)

    demo = add_command("demo", help="the paper's experiment in the simulated printer cell (needs the sim extra)")
    demo.add_argument("--object", default="bar_clamp", choices=OBJECT_NAMES)
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--variant", default="full", choices=["full", "stages1-10", "stages1-6"])
    demo.add_argument("--generator", default="graspnet", choices=NAMED_GENERATORS + COMBINED_GENERATORS,
                      help="stage 9 (default: the paper's, the learned one; graspnet+antipodal: the library's "
                      "default with a robot pose)")
    demo.add_argument("--segmentation", choices=["model", "truth"],
                      help="stage 3: the bundled Mask R-CNN (default, with the torch extra) or the simulator's mask")
    demo.add_argument("--out", default="results/demo", help="output folder")
    demo.set_defaults(run=_demo)

    ablation = add_command("ablation", help="the paper's ablation (Table I) in the simulated cell (resumable)")
    ablation.add_argument("--objects", default="all", help="all, or comma-separated names")
    ablation.add_argument("--trials", type=int, default=20, help="seeded placements per object (seeds 0..N-1)")
    ablation.add_argument("--seeds", help="comma-separated seeds instead of --trials")
    ablation.add_argument("--variants", default="stages1-6,stages1-10,full", help="comma-separated")
    ablation.add_argument("--generators", default="graspnet", help="comma-separated, of antipodal, graspnet, "
                          "graspnet+antipodal, antipodal+graspnet")
    ablation.add_argument("--workers", type=int, default=1, help="processes")
    ablation.add_argument("--config", help="YAML of PipelineConfig fields set over the cell's config in every "
                          "trial (say generator: {max_approach_spread: 3.1416}); kept in the records")
    ablation.add_argument("--out", required=True, help="output folder (records.jsonl there is resumed)")
    ablation.set_defaults(run=_ablation)

    dataset = add_command("make-dataset", help="synthetic segmentation images with COCO annotations")
    dataset.add_argument("--per-object", type=int, default=150)
    dataset.add_argument("--out", required=True, help="output folder")
    dataset.add_argument("--seed", type=int, default=0)
    dataset.add_argument("--val-fraction", type=float, default=0.2,
                         help="share of images in val.json (1: a test set, all in val.json)")
    dataset.add_argument("--workers", type=int, default=1, help="rendering processes")
    dataset.set_defaults(run=_make_dataset)

    grasp_data = add_command("make-grasp-data", help="grasps on procedural objects labelled by simulated trials")
    grasp_data.add_argument("--objects", type=int, default=400, help="objects (one shard each)")
    grasp_data.add_argument("--views", type=int, default=4, help="observations per object")
    grasp_data.add_argument("--grasps", type=int, default=160, help="labelled candidates per object")
    grasp_data.add_argument("--out", required=True, help="output folder (existing shards are kept)")
    grasp_data.add_argument("--seed", type=int, default=0, help="first object seed")
    grasp_data.add_argument("--printer", action="store_true",
                            help="inside the printer, seen and grasped from its open front, reachable by the arm")
    grasp_data.add_argument("--depth-noise", choices=("random", "d435"), default="random",
                            help="each view's depth noise drawn (edges dropped or flying, holes, ripple), or the "
                            "SDK's default (edges dropped)")
    grasp_data.add_argument("--clutter", type=_int_pair, default=(0, 0), metavar="LOW,HIGH",
                            help="other objects around the target on a 60 cm table, drawn from LOW..HIGH "
                            "(default 0,0: the target alone on the bed)")
    grasp_data.add_argument("--bin", action="store_true", help="the target (and its --clutter) in a 40 cm tote "
                            "with 12 cm walls, seen from above the walls")
    grasp_data.add_argument("--shelf", action="store_true", help="the target (and its --clutter) on a shelf's 40 cm "
                            "compartment under a board 30 cm up, seen and grasped from its open front")
    grasp_data.add_argument("--kinds", help="comma-separated procedural kinds to draw from, 'all' for every one "
                            "(default: those of the shipped weights' data; 'all' adds tubes, mugs, bowls, plates, "
                            "bananas), and 'mesh' for the objects of pybullet_data's mesh library (the 'meshes' "
                            "extra); e.g. all,mesh")
    grasp_data.add_argument("--workers", type=int, default=1, help="processes")
    grasp_data.set_defaults(run=_make_grasp_data)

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

    seg_eval = add_command("eval-segmenter", help="COCO mask and box AP of a trained segmenter (torch)")
    seg_eval.add_argument("--data", required=True, help="make-dataset folder")
    seg_eval.add_argument("--weights", required=True, help="train-segmenter's weights file")
    seg_eval.add_argument("--split", default="val", help="train or val (default val: never trained on)")
    seg_eval.add_argument("--min-score", type=float, default=0.05, help="detections kept for the AP")
    seg_eval.add_argument("--device", help="torch device (default: cuda when present)")
    seg_eval.add_argument("--out", required=True, help="output folder (ap.json)")
    seg_eval.set_defaults(run=_eval_segmenter)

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

    evaluation = add_command("eval-generator", help="grasp generators compared in simulated trials (sim extra)")
    evaluation.add_argument("--objects", nargs="+", help="mesh files (OBJ/STL, metres); default: the six paper objects")
    evaluation.add_argument("--procedural", type=int, metavar="N", help="instead, N held-out procedural objects "
                            "(every kind in turn, drawn from seeds --seed..)")
    evaluation.add_argument("--library", type=int, metavar="N", help="instead, N held-out objects of pybullet_data's "
                            "mesh library (the 'meshes' extra; make-grasp-data --kinds mesh never draws them)")
    evaluation.add_argument("--setting", choices=("printer", "table", "bin", "shelf"), default="printer",
                            help="inside the printer, on a cluttered table (2-6 other objects), in a tote or on a "
                                 "shelf with them")
    evaluation.add_argument("--trials", type=int, default=10, help="held-out scenes per object")
    evaluation.add_argument("--seat-depth", type=_seat_depth, help="the learned generator's graspnet.seat_depth, "
                            "m or 'learned' (default: off)")
    evaluation.add_argument("--generators", default="graspnet,graspnet_refined,antipodal")
    evaluation.add_argument("--weights", help="learned generator's weights (default: the bundled ones)")
    evaluation.add_argument("--seed", type=int, default=900_000, help="first scene seed")
    evaluation.add_argument("--tested", type=int, default=20, help="best grasps tried per scene and generator")
    evaluation.add_argument("--known-grasps", type=int, default=400, help="labelled to find the known-good ones")
    evaluation.add_argument("--workers", type=int, default=1, help="processes")
    evaluation.add_argument("--out", required=True, help="output folder")
    evaluation.set_defaults(run=_eval_generator)
    args = parser.parse_args(argv)
    logging.basicConfig(format="selgrasp: %(message)s", level=logging.WARNING)
    try:
        return args.run(args)
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as err:
        if args.debug:
            raise
        message, code = _error_message(err), 2 if isinstance(err, UsageError) else 1
        print(f"selgrasp: error: {message}", file=sys.stderr)
        raise CommandError(message, code) from None


def _error_message(err: Exception) -> str:
    """What the user reads: the message of a refused input or a failed step; for anything else (a bug, or a
    failure no check anticipated) its type too and where to look."""
    if isinstance(err, (ValueError, OSError, RuntimeError, ImportError)):  # UsageError among them
        return str(err)
    return f"{type(err).__name__}: {err} (unexpected; run again with --debug for the traceback)"


if __name__ == "__main__":
    sys.exit(main())
