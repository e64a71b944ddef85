"""Executed grasps on simulated tabletop clutter: the real-frame benchmark's setting where success can be tried.

    MUJOCO_GL=osmesa .venv/bin/python benchmarks/bench_sim_tabletop.py [--scenes 10] [--kinds all] [--config YAML]
        [--out DIR]

Each seeded scene (MuJoCo, ``selgrasp.sim``): 3-6 procedural objects of the real frames' kinds (boxes,
cylinders, superquadrics, cups, vessels, unions; ``--kinds all`` adds the printed parts' brackets, gears, clamps
and frames; 4-12 cm) dropped on a 60 cm table slab, seen
with D435 noise from a camera at a random azimuth, 35-70 degrees down and 0.6-1.0 m away, with no camera pose
given to the planner (as on the real frames). Each object with at least ``MIN_PIXELS`` visible pixels is a
target: the simulator's mask, ``selgrasp.pipeline.run`` with default settings (the table estimated, stage 9
``auto``), and the chosen grasp executed by the free-floating 2F-140 (``sim.trials.TrialRunner``: pre-grasp,
approach, close, lift 15 cm, shake; success = held by both pads, moved < 5 cm / 15 degrees in the hand).
Prints a table and writes ``DIR/sim-tabletop.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path

import numpy as np

from selgrasp.backend import package_versions
from selgrasp.config import PipelineConfig
from selgrasp.pipeline import run
from selgrasp.robot.grippers import load_gripper
from selgrasp.sim.camera import orbit, render
from selgrasp.sim.cell import TABLETOP, build_cell, settle
from selgrasp.sim.procedural import KINDS, random_object
from selgrasp.sim.trials import TrialRunner
from selgrasp.types import Observation

ROOT = Path(__file__).resolve().parents[1]
MIN_PIXELS = 500
TABLETOP_KINDS = ("box", "cylinder", "superquadric", "cup", "vessel", "union")  # the real frames' kinds of object


def scene(seed: int, kinds_from=TABLETOP_KINDS):
    """The settled cell of scene ``seed`` (objects of ``kinds_from``) and its noisy RGB-D view."""
    rng = np.random.default_rng(seed)
    kinds = [kinds_from[k] for k in rng.integers(len(kinds_from), size=rng.integers(3, 7))]
    objects = [random_object(rng, kind=kind, size_range=(0.04, 0.12), name=f"{kind}{i}")
               for i, kind in enumerate(kinds)]
    cell = build_cell(objects, TABLETOP, seed=seed, free_gripper=load_gripper(), frame=False)
    settle(cell)
    centre = np.array([0.0, 0.0, TABLETOP.bed_top])
    camera = orbit(centre, rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(35, 70)), rng.uniform(0.6, 1.0))
    return cell, objects, render(cell, camera, noise=True, rng=rng)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=10)
    parser.add_argument("--kinds", default="tabletop", help="tabletop (boxes, cylinders, superquadrics, cups, "
                        "vessels, unions: the real frames' kinds) or all (also the printed parts' brackets, gears, "
                        "clamps and frames)")
    parser.add_argument("--config", help="YAML PipelineConfig (default: the defaults)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "sim-tabletop")
    args = parser.parse_args()
    config = PipelineConfig.from_yaml(args.config) if args.config else PipelineConfig()
    rows = []
    for seed in range(args.scenes):
        cell, objects, rgbd = scene(seed, KINDS if args.kinds == "all" else TABLETOP_KINDS)
        for index, obj in enumerate(objects):
            mask = rgbd.segmentation == index
            if mask.sum() < MIN_PIXELS:
                continue
            start = time.perf_counter()
            result = run(Observation(rgbd.rgb, rgbd.depth, rgbd.K.astype(np.float32), mask), config)
            row = {"seed": seed, "object": obj.name,
                   "pixels": int(mask.sum()), "support": result.support.source, "plan_s": time.perf_counter() - start,
                   "generator": result.config.grasp_generator}
            if result.chosen is None:
                row.update(success=False, reason="no grasp chosen")
            else:
                T = rgbd.T_world_camera @ result.grasps.poses[result.chosen].astype(np.float64)
                trial = TrialRunner(cell, index).run(T, float(result.grasps.widths[result.chosen]))
                row.update(success=trial.success, reason=trial.reason)
            rows.append(row)
            print(f"scene {seed} {obj.name:<14} ({row['pixels']:6d} px, support {row['support']}): {row['reason']}",
                  flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    reasons = Counter(r["reason"] for r in rows)
    held = sum(r["success"] for r in rows)
    summary = {"kinds": args.kinds, "targets": len(rows), "held": held, "success": held / max(len(rows), 1),
               "reasons": dict(reasons),
               "support_estimated": sum(r["support"] == "estimated" for r in rows),
               "plan_s_median": float(np.median([r["plan_s"] for r in rows]))}
    (args.out / "sim-tabletop.json").write_text(json.dumps({"date": time.strftime("%Y-%m-%d %H:%M"),
                                                            "versions": package_versions(), "summary": summary,
                                                            "rows": rows}, indent=1))
    table = ["| kinds | scenes | targets | held | success | support estimated | median plan (s) | outcomes |",
             "|---|---:|---:|---:|---:|---:|---:|---|",
             f"| {args.kinds} | {args.scenes} | {len(rows)} | {held} | {100 * summary['success']:.0f} % | "
             f"{summary['support_estimated']} | {summary['plan_s_median']:.2f} | "
             + ", ".join(f"{k} {v}" for k, v in reasons.most_common()) + " |"]
    (args.out / "sim-tabletop.md").write_text("\n".join(table) + "\n")
    print("\n".join(table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
