"""Scale-out: grasp-data and full-cell trial throughput against workers (a process pool and a local Ray cluster,
the same seeds), and the collision check's throughput against the devices it is split over.

    python benchmarks/bench_scale.py [--objects 16] [--workers 1,2] [--sizes 100000x100000] [--out DIR]

Grasp data: `make_grasp_data` of ``--objects`` objects (seeds 5000..; 4 views, 80 labelled grasps each), timed
from the call to its return (start-up included: what a user waits for) and from the first object's result to
the last (the steady rate, what a long run gets), objects per minute; every run's shards are checked against
the first's. Collision: `check_collisions(..., devices=d)` for d = 1 .. every JAX device
(run with ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` to split a CPU, which shows the split's
overhead, not a speed-up: the devices share the cores), G x N grasps and points of `printer_scene`, median of
3 warm calls, and the share of linear scaling. Prints a table; writes scale-<device>.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import jax
import numpy as np
from _common import device_label
from printer_scene import aimed_grasps, scene_points

import selgrasp
from selgrasp.backend import package_versions
from selgrasp.experiments.grasp_data import GraspDataConfig, make_grasp_data

CONFIG = GraspDataConfig(views=4, grasps=80)  # half the default's trials per object


def grasp_data_rows(objects: int, workers: list[int]) -> list[dict]:
    rows, shards = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for executor in ("pool", "ray"):
            for w in workers:
                out, arrived = Path(tmp) / f"{executor}-{w}", []
                start = time.perf_counter()
                make_grasp_data(out, objects, seed=5000, config=CONFIG, workers=w,
                                ray="local" if executor == "ray" else None,
                                progress=lambda message, arrived=arrived: arrived.append(time.perf_counter()))
                seconds = time.perf_counter() - start
                if executor == "ray":
                    import ray

                    ray.shutdown()  # the next run starts a cluster of its own size
                made = {p.name: dict(np.load(p)) for p in sorted(out.glob("object_*.npz"))}
                first = shards.setdefault("first", made)
                same = made.keys() == first.keys() and all(
                    np.array_equal(made[n][k], first[n][k]) for n in first for k in first[n])
                steady = 60 * (len(arrived) - 1) / (arrived[-1] - arrived[0])  # first to last result: no start-up
                rows.append(dict(job="grasp data", executor=executor, workers=w, objects=objects, seconds=seconds,
                                 per_minute=60 * objects / seconds, steady_per_minute=steady, same_shards=same))
                print(f"grasp data {executor:4s} workers={w}: {seconds:6.1f} s, {rows[-1]['per_minute']:5.2f} "
                      f"objects/min ({steady:5.2f} after the first), shards equal to the first run's: {same}",
                      flush=True)
    base = {r["executor"]: r for r in rows if r["workers"] == workers[0]}
    for r in rows:
        r["speed_up"] = r["per_minute"] / base[r["executor"]]["per_minute"]
        r["steady_speed_up"] = r["steady_per_minute"] / base[r["executor"]]["steady_per_minute"]
    return rows


def trial_rows(trials: int, workers: list[int]) -> list[dict]:
    """Full-cell trials (the ablation's: graspnet, the full pipeline, the bar clamp and the gearbox, seeds 0..),
    each worker warming up first (``cell_trials._warm_up``: compiles, ~30 s); trials per minute from the first
    result to the last, and whether the records' outcomes are the first run's."""
    from selgrasp.experiments.cell_trials import CellJob, run_cell_trials

    jobs = [CellJob(name, seed) for seed in range(trials // 2) for name in ("bar_clamp", "gearbox")]
    rows, first = [], None
    for executor in ("pool", "ray"):
        for w in workers:
            start, arrived, reasons = time.perf_counter(), [], []
            for record in run_cell_trials(jobs, w, "local" if executor == "ray" else None):
                arrived.append(time.perf_counter())
                reasons.append(record["reason"])
            if executor == "ray":
                import ray

                ray.shutdown()
            first = first or reasons
            steady = 60 * (len(arrived) - 1) / (arrived[-1] - arrived[0])
            rows.append(dict(job="cell trials", executor=executor, workers=w, trials=len(jobs),
                             steady_per_minute=steady, seconds=time.perf_counter() - start,
                             same_outcomes=reasons == first))
            print(f"cell trials {executor:4s} workers={w}: {rows[-1]['seconds']:6.1f} s, {steady:5.2f} trials/min "
                  f"after the first, outcomes as the first run's: {reasons == first}", flush=True)
    base = {r["executor"]: r["steady_per_minute"] for r in rows if r["workers"] == workers[0]}
    for r in rows:
        r["steady_speed_up"] = r["steady_per_minute"] / base[r["executor"]]
    return rows


def collision_rows(sizes: list[tuple[int, int]]) -> list[dict]:
    gripper, rows = selgrasp.load_gripper(), []
    for G, N in sizes:
        points = selgrasp.PointCloud(scene_points(N))
        poses, widths = aimed_grasps(G, gripper.tcp_depth)
        reference = None
        for d in range(1, len(jax.devices()) + 1):
            verdict = selgrasp.check_collisions(poses, points, gripper, widths, backend="jax", devices=d)  # compiles
            times = []
            for _ in range(3):
                start = time.perf_counter()
                selgrasp.check_collisions(poses, points, gripper, widths, backend="jax", devices=d)
                times.append(time.perf_counter() - start)
            reference = verdict if reference is None else reference
            rows.append(dict(job="collision", G=G, N=N, devices=d, ms=1e3 * statistics.median(times),
                             same_verdicts=bool(np.array_equal(verdict, reference))))
        one = rows[-len(jax.devices())]["ms"]
        for r in rows[-len(jax.devices()):]:
            r["linear_share"] = one / (r["ms"] * r["devices"])
            print(f"collision G={G} N={N} devices={r['devices']}: {r['ms']:9.1f} ms, {100 * r['linear_share']:5.1f} % "
                  f"of linear, verdicts equal to one device's: {r['same_verdicts']}", flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--objects", type=int, default=16)
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    parser.add_argument("--sizes", default="100000x100000", help="comma-separated GxN for the collision rows")
    parser.add_argument("--trials", type=int, default=8, help="full-cell trials per run (0: none)")
    parser.add_argument("--skip-data", action="store_true", help="the collision rows alone")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args()
    name, label = device_label()
    workers = [int(w) for w in args.workers.split(",")]
    rows = [] if args.skip_data else grasp_data_rows(args.objects, workers)
    if args.trials and not args.skip_data:
        rows += trial_rows(args.trials, workers)
    rows += collision_rows([tuple(int(x) for x in s.split("x")) for s in args.sizes.split(",")])
    report = dict(device=name, jax_devices=[str(d) for d in jax.devices()], date=time.strftime("%Y-%m-%d %H:%M UTC",
                  time.gmtime()), versions=package_versions(), rows=rows)
    out = Path(args.out) / f"scale-{label}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
