"""Free-floating grasp trials: CPU MuJoCo throughput and the scripted-grasp sanity table.

    python benchmarks/bench_trials.py [--out DIR] [--workers 2]

Sanity: 100 hand-placed grasps straight down through the centre of each of the six objects (placed at the
bed's centre at a seeded yaw, closing axis within 0.5 rad of the printer's width so the hand clears the
gantry), and the same 100 moved 2 cm past the object's edge along the closing axis. Throughput: the same 200
trials, timed in one process and in ``--workers`` processes (cell building and settling excluded: they
happen once per process). Prints a table; writes trials-<device>.json and .md. MJX (GPU) is not here yet.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_collision import device_label  # noqa: E402

import selgrasp  # noqa: E402
from selgrasp.backend import package_versions  # noqa: E402
from selgrasp.sim.cell import build_cell, place_object, settle  # noqa: E402
from selgrasp.sim.objects import OBJECTS  # noqa: E402
from selgrasp.sim.trials import TrialPool, TrialRunner, topdown_grasp  # noqa: E402


def sanity_grasps(name: str, count: int, seed: int):
    """``count`` centred grasps and their 2 cm-off twins on ``name`` placed at the bed centre."""
    gripper = selgrasp.load_gripper()
    rng = np.random.default_rng(seed)
    yaw_object = float(rng.uniform(0, 2 * np.pi))
    cell = build_cell([name], seed=seed, free_gripper=gripper)
    place_object(cell, 0, (0.0, 0.0), yaw_object)
    settle(cell)
    runner = TrialRunner(cell)
    centred, off, widths = [], [], []
    for yaw in np.pi / 2 + rng.uniform(-0.5, 0.5, count):
        T, width = topdown_grasp(cell, gripper, yaw=float(yaw))
        miss = T.copy()
        miss[:3, 3] += (0.02 + width / 2) * T[:3, 0]
        centred.append(T)
        off.append(miss)
        widths.append(width)
    return runner, np.array(centred), np.array(off), np.array(widths), yaw_object


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    parser.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    name, label = device_label()
    counts = [17, 17, 17, 17, 16, 16]
    records, timings = [], {"1": 0.0, str(args.workers): 0.0}
    for obj, count in zip(OBJECTS, counts, strict=True):
        seed = args.seed + OBJECTS.index(obj)
        runner, centred, off, widths, yaw = sanity_grasps(obj, count, seed)
        poses = np.concatenate([centred, off])
        both = np.concatenate([widths, widths])
        start = time.perf_counter()
        results = [runner.run(T, w) for T, w in zip(poses, both, strict=True)]
        timings["1"] += time.perf_counter() - start
        with TrialPool(obj, seed=seed, workers=args.workers, xy=(0.0, 0.0), yaw=yaw) as pool:
            start = time.perf_counter()
            pooled = pool.run(poses, both)
            timings[str(args.workers)] += time.perf_counter() - start
        assert pooled == results, "a process pool must reproduce the single-process trials"
        for k, r in enumerate(results):
            records.append(dict(object=obj, seed=seed, kind="centred" if k < count else "2 cm off",
                                pose=poses[k].tolist(), width=float(both[k]), success=r.success, reason=r.reason,
                                slip=r.slip, tilt=r.tilt))
        print(f"{obj:9s}: centred {sum(r.success for r in results[:count])}/{count}, "
              f"off {sum(r.success for r in results[count:])}/{count}", flush=True)
    n = len(records)
    centred = [r for r in records if r["kind"] == "centred"]
    off = [r for r in records if r["kind"] != "centred"]
    rate = lambda rs: sum(r["success"] for r in rs) / len(rs)  # noqa: E731
    per_s = {w: n / t for w, t in timings.items()}
    reasons = Counter((r["kind"], r["reason"]) for r in records)
    info = dict(device=name, cpu=platform.processor(), date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                versions=package_versions(), trials_per_second=per_s, centred_success=rate(centred),
                off_success=rate(off),
                reasons={f"{k[0]}: {k[1]}": v for k, v in reasons.items()}, records=records)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"trials-{label}.json").write_text(json.dumps(info, indent=1))
    lines = [f"Device: {name}; {info['date']}; " + ", ".join(f"{k} {v}" for k, v in info["versions"].items()), "",
             "| measure | value | target |", "|---|---:|---:|",
             f"| trials per second, 1 process (CPU MuJoCo) | {per_s['1']:.1f} | >= 5 |",
             f"| trials per second, {args.workers} processes | {per_s[str(args.workers)]:.1f} | |",
             f"| success, {len(centred)} centred grasps | {100 * rate(centred):.0f} % | >= 95 % |",
             f"| success, {len(off)} grasps 2 cm off the object | {100 * rate(off):.0f} % | <= 5 % |", "",
             "Outcomes: " + ", ".join(f"{k[0]} {k[1]}: {v}" for k, v in sorted(reasons.items()))]
    table = "\n".join(lines)
    (out / f"trials-{label}.md").write_text(table + "\n")
    print("\n" + table)


if __name__ == "__main__":
    main()
