"""The planning commands: ``info``, ``check``, ``plan``, ``serve`` and ``example``."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from .. import __version__
from ..config import GRASP_GENERATORS
from ..errors import UsageError
from ..files import EXAMPLE_FILES, PLAN_FILES
from ..names import GRIPPER_NAMES
from ..outputs import OutputFile, OutputFolder
from ._common import checked_output


def add_commands(add_command) -> None:
    """The planning commands' parsers (``add_command``: the sub-parser factory of ``cli.main``)."""
    add_command("info", help="versions, backends and grippers").set_defaults(run=_info)
    for add in (_add_check, _add_plan, _add_serve, _add_example):
        add(add_command)


def _add_check(add_command) -> None:
    check = add_command("check", help="which grasps collide with a point cloud")
    check.add_argument("--poses", required=True, help="(G, 4, 4) T_world_grasp .npy, metres")
    check.add_argument("--points", required=True, help="(N, 3) world-frame points .npy, metres")
    check.add_argument("--widths", help="(G,) openings .npy, metres (default: fully open)")
    check.add_argument("--gripper", default="robotiq_2f140", help=f"one of {', '.join(sorted(GRIPPER_NAMES))} or a "
                       "gripper file (YAML/JSON: selgrasp.robot.gripper_file)")
    check.add_argument("--margin", type=float, default=0.0, help="clearance, metres")
    check.add_argument("--backend", default="auto", choices=["auto", "jax", "warp", "numpy"])
    check.add_argument("--out", default="collides.npy", help="output (G,) bool .npy")
    check.add_argument("--workers", type=int, default=1, help="processes the grasps are split over (with --ray "
                       "local: the cluster's CPUs)")
    check.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS", help="split them over a Ray cluster's "
                       "tasks (the ray extra): alone, a local one of --workers CPUs; with an address, that cluster")
    check.set_defaults(run=_check)


def _add_plan(add_command) -> None:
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


def _add_serve(add_command) -> None:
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


def _add_example(add_command) -> None:
    example = add_command("example", help="write the synthetic example scene selgrasp plan can read")
    example.add_argument("--out", required=True, help="output folder")
    example.add_argument("--seed", type=int, default=0, help="depth-noise seed")
    example.set_defaults(run=_example)


def _info(args) -> int:
    from ..backend import available_backends

    print(f"selgrasp {__version__}")
    print(f"backends: {', '.join(available_backends())}")
    print(f"grippers: {', '.join(GRIPPER_NAMES)}")
    return 0


def _load_npy(path: str, what: str) -> np.ndarray:
    if not Path(path).is_file():
        raise UsageError(f"{what}: file not found: {path}")
    try:
        return np.load(path)
    except (ValueError, OSError, EOFError) as err:  # truncated, not .npy, or pickled objects
        raise UsageError(f"{what}: cannot read {path} as a NumPy .npy array: {err}") from None


def _check(args) -> int:
    from ..transforms import check_poses_and_points

    out = checked_output(OutputFile, args.out)
    poses = _load_npy(args.poses, "--poses")
    points = _load_npy(args.points, "--points")
    widths = None if args.widths is None else _load_npy(args.widths, "--widths")
    try:
        check_poses_and_points(poses, points)  # before the kernels' imports (JAX: seconds)
    except (ValueError, TypeError) as err:
        raise UsageError(str(err)) from None
    from ..kernels.collision import check_collisions
    from ..robot.grippers import load_gripper

    try:
        gripper = load_gripper(args.gripper)
    except (ValueError, FileNotFoundError) as err:
        raise UsageError(f"--gripper: {err}") from None
    start = time.perf_counter()
    try:
        if args.workers > 1 or args.ray:
            from ..batch import check_in_tasks

            collides = check_in_tasks(poses, points, args.gripper, widths, args.margin, args.backend, args.workers,
                                      args.ray)
        else:
            collides = check_collisions(poses, points, gripper, widths, margin=args.margin, backend=args.backend)
    except (ValueError, TypeError) as err:
        raise UsageError(str(err)) from None
    ms = 1e3 * (time.perf_counter() - start)
    with out.writing() as path, open(path, "wb") as file:
        np.save(file, collides)
    print(f"{len(collides)} grasps, {int(collides.sum())} collide, {int((~collides).sum())} free "
          f"({len(points)} points, gripper {gripper.name}, {ms:.1f} ms incl. set-up) -> {args.out}")
    return 0


def _plan(args) -> int:
    out = checked_output(OutputFolder, args.out, outputs=PLAN_FILES)
    if args.server:
        from ..client import plan_remote

        return plan_remote(args, out)
    from ..plan_inputs import plan_inputs

    try:
        config, observation, state = plan_inputs(args)  # the files and settings checked before JAX loads
        from ..planner import Planner

        planner = Planner(config, warm=False)  # one plan: no warm-up
    except (ValueError, FileNotFoundError) as err:
        raise UsageError(str(err)) from None
    from ..pipeline.rejections import describe
    from ..report import write_outputs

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
    from ..config import PipelineConfig
    from ..planner import Planner
    from ..serve import serve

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
    out = checked_output(OutputFolder, args.out, outputs=EXAMPLE_FILES)
    from ..sim.synthetic import write_example

    with out.writing() as folder:
        paths = write_example(folder, seed=args.seed)
    print(f"wrote {', '.join(p.name for p in paths.values())} to {args.out} (depth scale 1000)")
    return 0
