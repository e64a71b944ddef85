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
import functools
import logging
import sys

from .. import __version__  # noqa: F401  (the version the parser's description names)
from ..errors import CommandError, UsageError
from . import experiments, planning, training

# The work's modules (JAX, Warp, trimesh, MuJoCo) are imported in the commands that use them, so that --help and
# argument errors answer at once.


def build_parser() -> argparse.ArgumentParser:
    """``selgrasp``'s parser: the global ``--debug`` and one sub-command per job (``run``: its function)."""
    parser = argparse.ArgumentParser(prog="selgrasp", description=__doc__.split("\n\n")[0],
                                     epilog="Exit codes: 0 done (no grasp found is an answer, not an error), 1 the "
                                            "work failed, 2 a bad argument, file or setting (refused before work).")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    debug = argparse.ArgumentParser(add_help=False)  # --debug after the command too (kept if given before it)
    debug.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    sub = parser.add_subparsers(dest="command", required=True)
    add_command = functools.partial(sub.add_parser, parents=[debug])
    for commands in (planning, experiments, training):
        commands.add_commands(add_command)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command ``argv`` names (default ``sys.argv[1:]``); returns its exit code, or raises
    ``CommandError`` (code 1: the work failed, 2: a bad argument, file or setting) once the error is printed."""
    args = build_parser().parse_args(argv)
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
