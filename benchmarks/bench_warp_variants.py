"""Warp collide-kernel variants on one device: covering-sphere sizes x bucket size.

    python benchmarks/bench_warp_variants.py [--out DIR]

Device-resident inputs; times the bucket build and the kernel separately (synchronised, median of 20)
and checks every variant's verdicts against the default one. Prints a table; writes warp-variants-<dev>.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import warp as wp
from _common import device_label  # noqa: E402
from printer_scene import aimed_grasps, scene_points  # noqa: E402

import selgrasp  # noqa: E402
from selgrasp.backend import (
    package_versions,  # noqa: E402
    warp_device,  # noqa: E402
)
from selgrasp.kernels._collision_warp import collide  # noqa: E402
from selgrasp.kernels._collision_warp_gripper import WarpGripper  # noqa: E402

CUBES = [(0.05, 0.025), (0.035, 0.02), (0.025, 0.015)]
BUCKET_FRACTIONS = [1.0, 0.5, 0.33]  # bucket side / largest sphere radius; the others only with the default cubes
SIZES = "10000x10000,10000x100000,100000x100000"


def median_ms(fn, reps: int) -> float:
    fn()
    wp.synchronize_device()
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        fn()
        wp.synchronize_device()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def time_variant(wg, poses, widths, points, bounds, out, reps: int) -> tuple[float, float, float]:
    """(build, kernel, build + kernel) medians in ms; leaves the verdicts in ``out``."""
    buckets = wg.buckets(points, bounds)

    def build():
        wg.buckets(points, bounds)

    def kernel():
        out.zero_()
        wg.launch(collide, poses, widths, buckets, 0.0, out)

    def both():
        out.zero_()
        wg.launch(collide, poses, widths, wg.buckets(points, bounds), 0.0, out)

    return median_ms(build, reps), median_ms(kernel, reps), median_ms(both, reps)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    parser.add_argument("--sizes", default=SIZES, help="comma-separated GxN")
    args = parser.parse_args()
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    device = warp_device()
    gripper = selgrasp.load_gripper()
    name, label = device_label()
    records = []
    for G, N in sizes:
        P, W = aimed_grasps(G, gripper.tcp_depth, seed=G)
        X = scene_points(N, seed=N)
        poses = wp.array(P.astype(np.float32), dtype=wp.mat44, device=device)
        widths = wp.array(W.astype(np.float32), dtype=float, device=device)
        points = wp.array(X.astype(np.float32), dtype=wp.vec3, device=device)
        out = wp.zeros(G, dtype=wp.int32, device=device)
        bounds = (X.min(axis=0), X.max(axis=0))
        reference = None
        for cubes in CUBES:
            for factor in BUCKET_FRACTIONS if cubes == CUBES[0] else BUCKET_FRACTIONS[:1]:
                wg = WarpGripper(gripper.sdf(), device, sphere_cubes=cubes)
                wg.bucket_cell = factor * float(wg.spheres.numpy()[:, 3].max())
                reps = 10 if G * N <= 1e9 else 3
                build_ms, kernel_ms, total_ms = time_variant(wg, poses, widths, points, bounds, out, reps)
                verdict = out.numpy().astype(bool)
                reference = verdict if reference is None else reference
                records.append(dict(benchmark="warp-variants", device=name, G=G, N=N, cubes=cubes,
                                    bucket_fraction=factor, spheres=wg.n_fixed + 2 * wg.n_finger, build_ms=build_ms,
                                    kernel_ms=kernel_ms, total_ms=total_ms, colliding_fraction=float(verdict.mean()),
                                    same_verdicts=bool(np.array_equal(verdict, reference)),
                                    versions=package_versions()))
                r = records[-1]
                print(f"G={G:6d} N={N:6d} cubes={cubes} bucket x{factor} spheres={r['spheres']:4d} "
                      f"build {build_ms:7.3f} kernel {kernel_ms:8.3f} total {total_ms:8.3f} ms "
                      f"same={r['same_verdicts']}", flush=True)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    Path(args.out, f"warp-variants-{label}.json").write_text(json.dumps(records, indent=1))
    print(f"\n{name}: best total per size")
    best_at_10k = min((r for r in records if r["G"] == r["N"] == 10_000), key=lambda r: r["total_ms"], default=None)
    if best_at_10k:
        tuning = [*best_at_10k["cubes"], best_at_10k["bucket_fraction"]]
        Path(args.out, "best-tuning.txt").write_text(",".join(map(str, tuning)))
    for G, N in sizes:
        rs = [r for r in records if r["G"] == G and r["N"] == N]
        best = min(rs, key=lambda r: r["total_ms"])
        print(f"  G={G} N={N}: {best['total_ms']:.3f} ms with cubes {best['cubes']}, bucket x{best['bucket_fraction']}"
              f" (default {rs[0]['total_ms']:.3f} ms)")


if __name__ == "__main__":
    main()
