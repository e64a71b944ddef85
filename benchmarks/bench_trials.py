"""Free-floating grasp trials: CPU MuJoCo throughput and the scripted-grasp sanity table.

    python benchmarks/bench_trials.py [--out DIR] [--workers 2]

Sanity: 100 hand-placed grasps straight down through the centre of each of the six objects (placed at the
bed's centre at a seeded yaw, closing axis within 0.5 rad of the printer's width so the hand clears the
gantry), and the same 100 moved 2 cm past the object's edge along the closing axis. Throughput: the same 200
trials, timed in one process and in ``--workers`` processes (cell building and settling excluded: they
happen once per process). Prints a table; writes trials-<device>.json and .md.

``--mjx``: the sanity grasps of ``--mjx-objects`` on the lean MJX cell, trial by trial with CPU MuJoCo and with
MJX (agreement), then ``--mjx-batch`` MJX trials at once (throughput); writes trials-mjx-<device>.json/.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections import Counter
from pathlib import Path

import numpy as np
from _common import device_label  # noqa: E402

import selgrasp  # noqa: E402
from selgrasp.backend import package_versions  # noqa: E402
from selgrasp.sim.cell import build_cell, place_object, settle  # noqa: E402
from selgrasp.sim.objects import OBJECTS  # noqa: E402
from selgrasp.sim.trials import TrialPool, TrialRunner, topdown_grasp  # noqa: E402


def sanity_grasps(name: str, count: int, seed: int, **cell_options):
    """``count`` centred grasps and their 2 cm-off twins on ``name`` placed at the bed centre (``cell_options``
    go to ``build_cell``)."""
    gripper = selgrasp.load_gripper()
    rng = np.random.default_rng(seed)
    yaw_object = float(rng.uniform(0, 2 * np.pi))
    cell = build_cell([name], seed=seed, free_gripper=gripper, **cell_options)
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




def mjx_benchmark(args, name: str, label: str) -> None:
    """MJX against CPU MuJoCo on the same lean cells: the sanity grasps of ``--mjx-objects`` (the shared set)
    trial by trial, then MJX throughput on ``--mjx-batch`` trials at once (compilation excluded), for each solver
    cap of ``--mjx-solver``. The tables are rewritten after every stage, so a run cut short reports what it
    measured."""
    from selgrasp.sim.mjx_trials import MjxTrials

    objects = args.mjx_objects.split(",")
    per = args.mjx_shared // (2 * len(objects))
    records, rows = [], []
    for obj in objects:
        seed = args.seed + OBJECTS.index(obj)
        runner, centred, off, widths, _ = sanity_grasps(obj, per, seed, lean=True)
        poses, both = np.concatenate([centred, off]), np.concatenate([widths, widths])
        start = time.perf_counter()
        cpu = [runner.run(T, w) for T, w in zip(poses, both, strict=True)]
        print(f"{obj}: {len(cpu)} CPU MuJoCo trials in {time.perf_counter() - start:.1f} s", flush=True)
        rng = np.random.default_rng(seed)
        repeats = -(-args.mjx_batch // len(poses))
        jitter = np.repeat(poses, repeats, axis=0)[: args.mjx_batch].copy()
        jitter[:, :3, 3] += rng.normal(0.0, 0.003, (len(jitter), 3))  # 3 mm: a batch of distinct trials
        wide = np.repeat(both, repeats)[: args.mjx_batch]
        for solver in args.mjx_solver.split(","):
            caps = {} if solver == "cell" else dict(zip(("iterations", "ls_iterations"), map(int, solver.split("/")),
                                                        strict=True))
            start = time.perf_counter()
            gpu = MjxTrials(runner.cell, batch=len(poses), **caps).run(poses, both)
            shared_s = time.perf_counter() - start
            for k, (a, b) in enumerate(zip(cpu, gpu, strict=True)):
                records.append(dict(object=obj, solver=solver, kind="centred" if k < per else "2 cm off",
                                    cpu=a.reason, mjx=b.reason, cpu_success=a.success, mjx_success=b.success,
                                    pose=poses[k].tolist(), width=float(both[k])))
            agree = sum(a.success == b.success for a, b in zip(cpu, gpu, strict=True))
            row = dict(object=obj, solver=solver, agree=agree, shared=len(cpu), cpu_held=sum(a.success for a in cpu),
                       mjx_held=sum(b.success for b in gpu), shared_s=shared_s)
            rows.append(row)
            print(f"{obj} solver {solver}: agree {agree}/{len(cpu)} (compile + run {shared_s:.0f} s)", flush=True)
            _write_mjx(args, name, label, records, rows)
            trials = MjxTrials(runner.cell, batch=args.mjx_batch, **caps)
            start = time.perf_counter()
            trials.compile()
            row["compile_s"] = time.perf_counter() - start
            start = time.perf_counter()
            batch = trials.run(jitter, wide)
            seconds = time.perf_counter() - start
            row.update(batch_held=sum(r.success for r in batch), batch=len(batch), batch_s=seconds,
                       trials_per_minute=len(batch) / seconds * 60)
            print(f"{obj} solver {solver}: {len(batch)} distinct trials in {seconds:.1f} s", flush=True)
            _write_mjx(args, name, label, records, rows)


def _write_mjx(args, name: str, label: str, records: list, rows: list) -> None:
    info = dict(device=name, date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), versions=package_versions(),
                cell="lean", rows=rows, records=records)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"trials-mjx-{label}.json").write_text(json.dumps(info, indent=1))
    lines = [f"Device: {name}; {info['date']}; " + ", ".join(f"{k} {v}" for k, v in info["versions"].items()), "",
             "Solver: MJX's caps on constraint-solver / line-search iterations ('cell': the cell's 100 / 50).", "",
             "| object | solver | agree (CPU vs MJX) | CPU held | MJX held | disagreements | compile s | "
             "MJX batch held | batch s | trials / min |", "|---|---|---:|---:|---:|---|---:|---:|---:|---:|"]
    for r in rows:
        mine = [x for x in records if x["object"] == r["object"] and x["solver"] == r["solver"]]
        why = Counter(f"cpu {x['cpu']} / mjx {x['mjx']}" for x in mine if x["cpu_success"] != x["mjx_success"])
        tail = (f"{r['compile_s']:.0f} | {r['batch_held']}/{r['batch']} | {r['batch_s']:.1f} | "
                f"{r['trials_per_minute']:.3g}" if "batch" in r else "| not run | |")
        lines.append(f"| {r['object']} | {r['solver']} | {r['agree']}/{r['shared']} | {r['cpu_held']} | "
                     f"{r['mjx_held']} | {', '.join(f'{k}: {v}' for k, v in why.items()) or 'none'} | {tail} |")
    lines += ["", "Targets: agreement >= 90 % of the shared grasps; >= 1 000 trials per minute."]
    table = "\n".join(lines)
    (out / f"trials-mjx-{label}.md").write_text(table + "\n")
    print("\n" + table, flush=True)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    parser.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--mjx", action="store_true", help="MJX vs CPU MuJoCo and MJX throughput (for a GPU)")
    parser.add_argument("--mjx-objects", default="gearbox,vase")
    parser.add_argument("--mjx-shared", type=int, default=200, help="shared grasps, half centred, half off")
    parser.add_argument("--mjx-batch", type=int, default=2048)
    parser.add_argument("--mjx-solver", default="cell",
                        help="comma-separated MJX solver caps, 'iterations/ls_iterations' or 'cell' (the cell's)")
    args = parser.parse_args()
    name, label = device_label()
    if args.mjx:
        mjx_benchmark(args, name, label)
        return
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
