"""The experiment commands (the sim extra): ``demo``, ``ablation``, ``make-dataset``, ``make-grasp-data`` and
``eval-generator``."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from ..config import COMBINED_GENERATORS, NAMED_GENERATORS
from ..errors import UsageError
from ..files import DEMO_FILES, EVAL_FILES
from ..names import OBJECT_NAMES
from ..outputs import OutputFolder
from ..run_folders import check_free
from ._common import checked_output, maskrcnn_module, progress_bar


def add_commands(add_command) -> None:
    """The experiment commands' parsers (``add_command``: the sub-parser factory of ``cli.main``)."""
    for add in (_add_demo, _add_ablation, _add_dataset, _add_grasp_data, _add_eval_generator):
        add(add_command)


def _add_demo(add_command) -> None:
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


def _add_ray(parser) -> None:
    parser.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                        help="run the jobs as tasks of a Ray cluster (the ray extra): alone, a local one of --workers "
                        "CPUs; with an address (auto, host:port), that cluster (records written here as results come)")


def _add_ablation(add_command) -> None:
    ablation = add_command("ablation", help="the paper's ablation (Table I) in the simulated cell (resumable)")
    ablation.add_argument("--objects", default="all", help="all, or comma-separated names")
    ablation.add_argument("--trials", type=int, default=20, help="seeded placements per object (seeds 0..N-1)")
    ablation.add_argument("--seeds", help="comma-separated seeds instead of --trials")
    ablation.add_argument("--variants", default="stages1-6,stages1-10,full", help="comma-separated")
    ablation.add_argument("--generators", default="graspnet", help="comma-separated, of antipodal, graspnet, "
                          "graspnet+antipodal, antipodal+graspnet")
    ablation.add_argument("--workers", type=int, default=1, help="processes (with --ray local: the cluster's CPUs)")
    _add_ray(ablation)
    ablation.add_argument("--config", help="YAML of PipelineConfig fields set over the cell's config in every "
                          "trial (say generator: {max_approach_spread: 3.1416}); kept in the records")
    ablation.add_argument("--out", required=True, help="output folder (records.jsonl there is resumed)")
    ablation.set_defaults(run=_ablation)


def _add_dataset(add_command) -> None:
    dataset = add_command("make-dataset", help="synthetic segmentation images with COCO annotations")
    dataset.add_argument("--per-object", type=int, default=150)
    dataset.add_argument("--out", required=True, help="output folder")
    dataset.add_argument("--seed", type=int, default=0)
    dataset.add_argument("--val-fraction", type=float, default=0.2,
                         help="share of images in val.json (1: a test set, all in val.json)")
    dataset.add_argument("--workers", type=int, default=1,
                         help="rendering processes (with --ray local: the cluster's CPUs)")
    _add_ray(dataset)
    dataset.set_defaults(run=_make_dataset)


def _add_grasp_data(add_command) -> None:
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
    grasp_data.add_argument("--workers", type=int, default=1, help="processes (with --ray local: the cluster's CPUs)")
    _add_ray(grasp_data)
    grasp_data.set_defaults(run=_make_grasp_data)


def _add_eval_generator(add_command) -> None:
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
    evaluation.add_argument("--workers", type=int, default=1, help="processes (with --ray local: the cluster's CPUs)")
    _add_ray(evaluation)
    evaluation.add_argument("--out", required=True, help="output folder")
    evaluation.set_defaults(run=_eval_generator)


def _demo(args) -> int:
    from ..experiments.demo import run_demo
    from ..report import write_demo_outputs
    from ..robot.grippers import load_gripper

    def progress(stage: str) -> None:
        print(f"  stage {stage}", file=sys.stderr, flush=True)

    out = checked_output(OutputFolder, args.out, outputs=DEMO_FILES)
    print(f"selgrasp demo: {args.object}, seed {args.seed}, variant {args.variant}", file=sys.stderr)
    if args.segmentation == "model":
        maskrcnn_module("demo --segmentation model")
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
    from ..experiments.dataset import write_dataset

    paths = write_dataset(args.out, per_object=args.per_object, seed=args.seed, val_fraction=args.val_fraction,
                          workers=args.workers, progress=progress_bar(args.per_object * len(OBJECT_NAMES), "image"),
                          ray=args.ray)
    print(f"wrote {paths['train']} and {paths['val']} (COCO) and the images under {args.out}/images")
    return 0


def _ablation(args) -> int:
    check_free(args.out, "ablation")
    from ..config import yaml_mapping
    from ..experiments.ablation import run_ablation
    from ..sim.objects import OBJECTS

    objects = list(OBJECTS) if args.objects == "all" else args.objects.split(",")
    generators, variants = args.generators.split(","), args.variants.split(",")
    trials = [int(s) for s in args.seeds.split(",")] if args.seeds else args.trials
    total = len(objects) * (len(trials) if args.seeds else trials) * len(generators) * len(variants)

    advance = progress_bar(None, "trial")  # records already there are resumed, not counted

    def show(record):
        show.count += 1
        advance(f"[{show.count} new, {total} in all] {record['variant']} {record['generator']} {record['object']} "
                f"seed {record['seed']}: {record['reason']}")

    show.count = 0
    try:
        overrides = yaml_mapping(args.config) if args.config else None
        by_generator = run_ablation(objects, trials, args.out, generators, variants, args.workers, show, overrides,
                                    args.ray)
    except (ValueError, FileNotFoundError) as err:
        raise UsageError(str(err)) from None
    for generator, summary in by_generator.items():
        rates = (f"{v} {s['overall']:.2f} ({s['trials']} trials)" for v, s in summary.items())
        print(f"{generator}: " + ", ".join(rates))
    print(f"wrote {args.out}/ablation.json, by_generator.json, ablation.png and records.jsonl")
    return 0


def _int_pair(text: str) -> tuple[int, int]:
    """argparse type: "LOW,HIGH" -> (LOW, HIGH), two integers."""
    try:
        low, high = (int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LOW,HIGH (two integers), got {text!r}") from None
    return low, high


def _make_grasp_data(args) -> int:
    check_free(args.out, "make-grasp-data")
    from ..experiments.grasp_data import GraspDataConfig, make_grasp_data
    from ..sim.procedural import KINDS, LIBRARY_KIND, TABLE_KINDS

    kinds = tuple(k for name in args.kinds.split(",") for k in (KINDS + TABLE_KINDS if name == "all" else (name,))) \
        if args.kinds else None
    try:
        config = GraspDataConfig(views=args.views, grasps=args.grasps, printer=args.printer,
                                 depth_noise=args.depth_noise, clutter=args.clutter, kinds=kinds, bin=args.bin,
                                 shelf=args.shelf)
    except ValueError as err:
        raise UsageError(f"make-grasp-data: {err}") from None
    if LIBRARY_KIND in (kinds or ()):
        from ..sim.mesh_library import library_root

        library_root()  # the package is there, before any worker starts
    summary = make_grasp_data(args.out, args.objects, seed=args.seed, config=config, workers=args.workers,
                              progress=progress_bar(None, "object"), ray=args.ray)  # shards there are skipped
    print(f"{args.out}: {summary['objects']} objects, {summary['grasps']} grasps labelled "
          f"({summary['trials']} by trials), {summary['successes']} held; {summary['unseen']} hidden from every view")
    return 0


def _seat_depth(text: str):
    """``--seat-depth``: a depth in m or the word "learned"."""
    if text == "learned":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a depth in m or 'learned', got {text!r}") from None


def _eval_generator(args) -> int:
    from ..experiments.eval_generator import (
        EvalConfig,
        eval_figures,
        evaluate_generators,
        held_out_meshes,
        held_out_objects,
    )
    from ..sim.objects import OBJECTS, load_object, object_file

    output = checked_output(OutputFolder, args.out, outputs=EVAL_FILES)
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
                                          progress=progress_bar(1 + len(objects) * args.trials, "scene"), ray=args.ray)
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
