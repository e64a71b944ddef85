"""Where the tiled Warp check spends its time on CUDA (benchmarks only): the tiles' build (Morton keys, sort,
spheres) apart from the launch, at 10k x 10k and 100k x 100k on the printer scene, inputs resident.

    python benchmarks/bench_warp_tiles.py
    python -c "import selgrasp.kernels._collision_warp_tiles as t; t.TILE = 32; import bench_warp_tiles as b; b.main()"
    (the second from benchmarks/, before the module is compiled: another tile size)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).parent))
from printer_scene import aimed_grasps, scene_points  # noqa: E402

import selgrasp  # noqa: E402
from selgrasp.kernels.collision import _warp_gripper  # noqa: E402


def best_ms(fn, repeats=20):
    fn()
    wp.synchronize()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        wp.synchronize()
        times.append(time.perf_counter() - start)
    return min(times) * 1e3


def row(wg, device: str, G: int, N: int, tcp_depth: float) -> str:
    P, W = aimed_grasps(G, tcp_depth, seed=G)
    X = scene_points(N, seed=N)
    poses = wp.array(P.astype(np.float32), dtype=wp.mat44, device=device)
    widths = wp.array(W.astype(np.float32), dtype=float, device=device)
    points = wp.array(X.astype(np.float32), dtype=wp.vec3, device=device)
    bounds = (X.min(axis=0), X.max(axis=0))
    out = wp.zeros(G, dtype=wp.int32, device=device)
    tiles = wg.tiles(points, bounds)
    build = best_ms(lambda: wg.tiles(points, bounds))
    launch = best_ms(lambda: (out.zero_(), wg.collide_tiles(poses, widths, tiles, 0.0, out)))
    both = best_ms(lambda: (out.zero_(), wg.collide_tiles(poses, widths, wg.tiles(points, bounds), 0.0, out)))
    return (f"{device} G={G} N={N}: tiles build {build:.3f} ms, launch {launch:.3f} ms, both {both:.3f} ms "
            f"(no read-back); colliding {out.numpy().mean():.2f}")


def main():
    device = "cuda:0" if wp.is_cuda_available() else "cpu"
    gripper = selgrasp.load_gripper()
    wg = _warp_gripper(gripper, device)
    for G, N in ((10_000, 10_000), (100_000, 100_000)):
        print(row(wg, device, G, N, gripper.tcp_depth), flush=True)


if __name__ == "__main__":
    main()
