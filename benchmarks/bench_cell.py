"""Full-cell trials: the whole pipeline on the wrist camera's view, executed by the UR5 inside the printer.

    python benchmarks/bench_cell.py [--seeds 3] [--variants full] [--generators graspnet] [--workers 2] [--out DIR]

For each of the six objects and seeds 0..N-1 (the object's place and yaw on the bed come from the seed), one
``selgrasp.experiments.cell_trials.cell_trial`` per variant and stage-9 generator (the demo: render, plan,
execute). Prints per-object success and the outcome counts; writes cell-<device>.json (every trial's record) and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import Counter
from pathlib import Path

from _common import device_label  # noqa: E402

from selgrasp.backend import package_versions  # noqa: E402
from selgrasp.experiments.cell_trials import CellJob, run_cell_trials  # noqa: E402
from selgrasp.experiments.demo import VARIANTS  # noqa: E402
from selgrasp.sim.objects import OBJECTS  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--variants", default="full", help=f"comma-separated, of {','.join(VARIANTS)}")
    parser.add_argument("--generators", default="graspnet", help="comma-separated, of antipodal,graspnet")
    parser.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args()
    rows = [(v, g) for v in args.variants.split(",") for g in args.generators.split(",")]
    name, label = device_label()
    jobs = [CellJob(obj, seed, v, g) for v, g in rows for obj in OBJECTS for seed in range(args.seeds)]
    start, records = time.perf_counter(), []
    for record in run_cell_trials(jobs, args.workers):
        records.append(record)
        print(f"{record['variant']:10s} {record['generator']:9s} {record['object']:9s} seed {record['seed']}: "
              f"{record['reason']}", flush=True)
    elapsed = time.perf_counter() - start
    info = dict(device=name, date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), versions=package_versions(),
                seconds=elapsed, workers=args.workers, records=records)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"cell-{label}.json").write_text(json.dumps(info, indent=1))
    header = "| variant | generator | " + " | ".join(OBJECTS) + " | overall |"
    lines = [f"Device: {name}; {info['date']}; {len(records)} trials in {elapsed:.0f} s on {args.workers} "
             "processes; " + ", ".join(f"{k} {v}" for k, v in info["versions"].items()), "", header,
             "|---" * (len(OBJECTS) + 3) + "|"]
    for v, g in rows:
        mine = [r for r in records if r["variant"] == v and r["generator"] == g]
        cells = [f"{sum(r['success'] for r in mine if r['object'] == o)}/{sum(r['object'] == o for r in mine)}"
                 for o in OBJECTS]
        lines.append(f"| {v} | {g} | " + " | ".join(cells) + f" | {sum(r['success'] for r in mine)}/{len(mine)} |")
    lines.append("")
    for v, g in rows:
        reasons = Counter(r["reason"] for r in records if r["variant"] == v and r["generator"] == g)
        lines.append(f"Outcomes ({v}, {g}): " + ", ".join(f"{k}: {n}" for k, n in reasons.most_common()))
    table = "\n".join(lines)
    (out / f"cell-{label}.md").write_text(table + "\n")
    print("\n" + table)


if __name__ == "__main__":
    main()
