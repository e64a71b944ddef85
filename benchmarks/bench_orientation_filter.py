"""What stage 10 (the orientation filter) removes in the cell: how many of the grasps scoring > 0.8 it rejects,
and how many of those the arm could have reached (an IK solution at the pre-grasp, grasp and lift).

    python benchmarks/bench_orientation_filter.py [--seeds 3] [--generator antipodal]
        [--config benchmarks/configs/approach-every-side.yaml] [--out DIR]

For each object and seed 0..N-1: the demo up to a planned grasp (``run_demo(execute=False)``, variant
stages1-6, the config's overrides when given), never executed; counts on the view it ended on. Prints a table;
writes orientation-filter-<generator>[-<config name>].json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from selgrasp.config import yaml_mapping
from selgrasp.experiments.demo import run_demo
from selgrasp.sim.objects import OBJECTS


def filter_counts(plan) -> dict:
    """Of the grasps scoring > the threshold on ``plan`` (a ``PlanResult`` with a robot pose): those stage 10
    kept and rejected, and of each how many have an IK solution (finite ``ik_cost``)."""
    reachable = np.isfinite(plan.ik_cost)
    kept = plan.stage_masks["orientation"]
    rejected = plan.stage_masks["score"] & ~kept
    return dict(kept=int(kept.sum()), kept_reachable=int((kept & reachable).sum()), rejected=int(rejected.sum()),
                rejected_reachable=int((rejected & reachable).sum()))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--generator", default="antipodal")
    parser.add_argument("--config", help="YAML of PipelineConfig overrides (as selgrasp ablation --config)")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args()
    overrides = yaml_mapping(args.config) if args.config else None
    rows = []
    for obj in OBJECTS:
        for seed in range(args.seeds):
            demo = run_demo(obj, seed=seed, variant="stages1-6", generator=args.generator, execute=False,
                            overrides=overrides)
            if demo.plan is not None:
                rows.append(dict(object=obj, seed=seed, **filter_counts(demo.plan)))
                print(f"  {obj} seed {seed}: {rows[-1]}", flush=True)
    total = {k: sum(r[k] for r in rows) for k in ("kept", "kept_reachable", "rejected", "rejected_reachable")}
    name = args.generator + (f"-{Path(args.config).stem}" if args.config else "")
    print(f"\n{name}, {len(rows)} views: stage 10 kept {total['kept']} of the grasps scoring > 0.8 "
          f"({total['kept_reachable']} reachable) and rejected {total['rejected']} "
          f"({total['rejected_reachable']} reachable)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"orientation-filter-{name}.json").write_text(json.dumps(dict(
        generator=args.generator, overrides=overrides, views=rows, total=total), indent=1))


if __name__ == "__main__":
    main()
