"""Repeatability (the paper's Fig. 12): each object at two fixed poses on the bed, the full pipeline in the
cell ``--attempts`` times at each; between attempts only the seed changes, which draws the camera's depth
noise (the pipeline's own seed stays 0).

    python benchmarks/bench_repeatability.py [--objects all] [--attempts 15] [--generator graspnet]
        [--workers 2] [--out DIR]

Writes DIR/records.jsonl (resumable: a rerun runs only what is missing), DIR/repeatability.json
``{object: {pose name: {"pose", "rate", "ci", "attempts", "reasons"}}}`` and DIR/repeatability.png; prints
a table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from selgrasp.experiments.ablation import run_records
from selgrasp.experiments.cell_trials import CellJob
from selgrasp.experiments.eval_generator import wilson
from selgrasp.sim.objects import OBJECTS

# (x, y, yaw) on the bed (world m, rad): its centre; and 4 cm towards the back and the left, turned a quarter
POSES = {"centre": (0.0, 0.0, 0.0), "back-left": (0.04, 0.04, float(np.pi / 2))}


def summarise(records: list[dict]) -> dict:
    summary = {}
    for obj in OBJECTS:
        for name, pose in POSES.items():
            mine = [r for r in records if r["object"] == obj and tuple(r["pose"]) == pose]
            if mine:
                wins = sum(r["success"] for r in mine)
                summary.setdefault(obj, {})[name] = dict(
                    pose=list(pose), rate=wins / len(mine), ci=wilson(wins, len(mine)), attempts=len(mine),
                    reasons=dict(Counter(r["reason"] for r in mine).most_common()))
    return summary


def figure(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.4))
    objects = list(summary)
    for k, name in enumerate(POSES):
        rates = np.array([summary[o].get(name, {}).get("rate", np.nan) for o in objects])
        ci = np.array([summary[o].get(name, {}).get("ci", (np.nan, np.nan)) for o in objects])
        x = np.arange(len(objects)) + (k - 0.5) * 0.4
        ax.bar(x, rates, 0.4, label=f"pose {name}", yerr=np.abs(ci.T - rates), capsize=2)
    ax.set_xticks(np.arange(len(objects)), objects, fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_title("repeatability: one pose, repeated attempts (full pipeline, simulated cell)", fontsize=9)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--objects", default="all", help="all, or comma-separated names")
    parser.add_argument("--attempts", type=int, default=15)
    parser.add_argument("--generator", default="graspnet")
    parser.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "repeatability"))
    args = parser.parse_args()
    objects = list(OBJECTS) if args.objects == "all" else args.objects.split(",")
    if unknown := [o for o in objects if o not in OBJECTS]:
        raise SystemExit(f"--objects: {unknown} are not among {list(OBJECTS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [CellJob(o, seed, "full", args.generator, pose=pose) for o in objects for pose in POSES.values()
            for seed in range(args.attempts)]

    def show(record):
        print(f"  {record['object']} {record['pose']} seed {record['seed']}: {record['reason']}", file=sys.stderr,
              flush=True)

    summary = summarise(run_records(jobs, out / "records.jsonl", args.workers, show))
    (out / "repeatability.json").write_text(json.dumps(summary, indent=1))
    figure(summary, out / "repeatability.png")
    print("| object | " + " | ".join(f"pose {n} {[round(float(x), 2) for x in p]}" for n, p in POSES.items()) + " |")
    print("|---|" + "---:|" * len(POSES))
    for obj, poses in summary.items():
        cells = [f"{poses[n]['rate']:.2f} ({poses[n]['attempts']})" if n in poses else "-" for n in POSES]
        print(f"| {obj} | " + " | ".join(cells) + " |")
    print(f"wrote {out}/repeatability.json, repeatability.png and records.jsonl")


if __name__ == "__main__":
    main()
