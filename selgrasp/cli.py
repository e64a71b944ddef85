"""Command line: argument parsing and files only; the work is done by the library.

    selgrasp info                                  versions, backends, grippers
    selgrasp check --poses P.npy --points X.npy    which grasps collide (writes a (G,) bool .npy)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from . import __version__, available_backends, check_collisions, load_gripper
from .robot.grippers import GRIPPERS


def _load_npy(path: str, what: str) -> np.ndarray:
    if not Path(path).is_file():
        raise SystemExit(f"selgrasp: {what} file not found: {path}")
    return np.load(path)


def _check(args) -> int:
    gripper = load_gripper(args.gripper)
    poses = _load_npy(args.poses, "--poses")
    points = _load_npy(args.points, "--points")
    widths = None if args.widths is None else _load_npy(args.widths, "--widths")
    start = time.perf_counter()
    try:
        collides = check_collisions(poses, points, gripper, widths, margin=args.margin, backend=args.backend)
    except (ValueError, TypeError) as err:
        raise SystemExit(f"selgrasp: {err}") from None
    ms = 1e3 * (time.perf_counter() - start)
    np.save(args.out, collides)
    print(f"{len(collides)} grasps, {int(collides.sum())} collide, {int((~collides).sum())} free "
          f"({len(points)} points, gripper {gripper.name}, {ms:.1f} ms incl. set-up) -> {args.out}")
    return 0


def _info(args) -> int:
    print(f"selgrasp {__version__}")
    print(f"backends: {', '.join(available_backends())}")
    print(f"grippers: {', '.join(GRIPPERS)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="selgrasp", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("info", help="versions, backends and grippers").set_defaults(run=_info)
    check = sub.add_parser("check", help="which grasps collide with a point cloud")
    check.add_argument("--poses", required=True, help="(G, 4, 4) T_world_grasp .npy, metres")
    check.add_argument("--points", required=True, help="(N, 3) world-frame points .npy, metres")
    check.add_argument("--widths", help="(G,) openings .npy, metres (default: fully open)")
    check.add_argument("--gripper", default="robotiq_2f140", choices=sorted(GRIPPERS))
    check.add_argument("--margin", type=float, default=0.0, help="clearance, metres")
    check.add_argument("--backend", default="auto", choices=["auto", "jax", "warp", "numpy"])
    check.add_argument("--out", default="collides.npy", help="output (G,) bool .npy")
    check.set_defaults(run=_check)
    args = parser.parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
