"""The tiled Warp check's variants on one device, in one process (benchmarks only): the tiles' build (Morton
keys, sort, spheres) apart from the two passes, tile and group sizes, the pair list on or off (off = every
group that may hit walked by the first pass's thread; group 1 and no list = the one-pass kernel before the
two passes), the same kernels inside ``jax.jit`` (tiles built in JAX), and the naive one-thread-per-pair
kernel, at 10k x 10k and 100k x 100k on the printer scene, inputs resident, verdicts left on the device,
medians of 20 runs.

    python benchmarks/bench_warp_tiles.py [--out DIR]     (writes DIR/warp-tiles-<device>.json)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import naive_warp  # noqa: E402
import numpy as np
import warp as wp
from _common import device_label  # noqa: E402
from bench_warp_variants import median_ms  # noqa: E402
from printer_scene import aimed_grasps, scene_points  # noqa: E402

import selgrasp  # noqa: E402
from selgrasp.kernels import _collision_warp_tiles as tiled  # noqa: E402
from selgrasp.kernels.collision import _kernel_grids, _warp_gripper  # noqa: E402

VARIANTS = [  # (tile, group, pair list)
    (8, 1, False), (8, 8, False), (8, 8, True), (8, 4, True), (8, 16, True), (16, 4, True), (4, 16, True)]
REPS = 20


def warp_rows(wg, device, P, W, X, want) -> list[dict]:
    poses = wp.array(P.astype(np.float32), dtype=wp.mat44, device=device)
    widths = wp.array(W.astype(np.float32), dtype=float, device=device)
    points = wp.array(X.astype(np.float32), dtype=wp.vec3, device=device)
    bounds = (X.min(axis=0), X.max(axis=0))
    out = wp.zeros(len(P), dtype=wp.int32, device=device)
    rows = []
    for tile, group, listed in VARIANTS:
        sizes = dict(tile=tile, group=group)
        options = dict(pair_slots=1 << 22 if listed else 0)
        tiles = wg.tiles(points, bounds, **sizes)
        build = median_ms(lambda: wg.tiles(points, bounds, **sizes), REPS)  # noqa: B023
        passes = median_ms(lambda: (out.zero_(), wg.collide_tiles(poses, widths, tiles, 0.0, out, **options)),  # noqa: B023
                           REPS)
        both = median_ms(lambda: (out.zero_(), wg.collide_tiles(  # noqa: B023
            poses, widths, wg.tiles(points, bounds, **sizes), 0.0, out, **options)), REPS)  # noqa: B023
        got = out.numpy().astype(bool)
        rows.append(dict(variant=f"warp tile {tile} group {group} " + ("list" if listed else "in place"),
                         build_ms=build, check_ms=passes, total_ms=both, disagree=int((got != want).sum())))
    naive = naive_warp.prepare(selgrasp.load_gripper(), device)(P, W, X)
    got = naive()
    rows.append(dict(variant="warp naive (grasp, point) pairs", build_ms=0.0,
                     check_ms=median_ms(naive, REPS), total_ms=median_ms(naive, REPS),
                     disagree=int((got != want).sum())))
    return rows


def jax_rows(gripper, P, W, X, want) -> list[dict]:
    import jax
    import jax.numpy as jnp

    from selgrasp.kernels import _collision_jax
    from selgrasp.kernels.collision import _tiled_mask

    grids = _kernel_grids(gripper)
    args = [jnp.asarray(a, jnp.float32) for a in (P, W, X)]
    valid = jnp.ones(len(X), bool)
    tiles = jax.jit(tiled.jax_tiles)
    fns = {"jax: warp tiles in jax.jit (collision_mask)": lambda: _tiled_mask(grids, *args, valid, jnp.float32(0)),
           "jax: pure JAX kernel": lambda: _collision_jax.collision_mask(grids, *args, 0.0)}
    rows = []
    build = median_ms(lambda: jax.block_until_ready(tiles(args[2], valid)), REPS)
    for name, fn in fns.items():
        got = np.asarray(fn())
        total = median_ms(lambda: jax.block_until_ready(fn()), REPS)  # noqa: B023
        rows.append(dict(variant=name, build_ms=build if "tiles" in name else 0.0, check_ms=total - (
            build if "tiles" in name else 0.0), total_ms=total, disagree=int((got != want).sum())))
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--sizes", default="10000x10000,100000x100000")
    args = parser.parse_args(argv)
    device = "cuda:0" if wp.is_cuda_available() else "cpu"
    gripper = selgrasp.load_gripper()
    wg = _warp_gripper(gripper, device)
    results = []
    for size in args.sizes.split(","):
        G, N = (int(v) for v in size.split("x"))
        P, W = aimed_grasps(G, gripper.tcp_depth, seed=G)
        X = scene_points(N, seed=N)
        want = selgrasp.check_collisions(P, X, gripper, W, backend="warp")  # the bucket walks
        rows = warp_rows(wg, device, P, W, X, want) + jax_rows(gripper, P, W, X, want)
        print(f"\n{device_label()[0]}  G={G} N={N}  colliding {want.mean():.2f}  (ms, medians of {REPS})")
        print(f"{'variant':48s} {'build':>8s} {'check':>8s} {'total':>8s} {'disagree':>8s}")
        for r in rows:
            print(f"{r['variant']:48s} {r['build_ms']:8.3f} {r['check_ms']:8.3f} {r['total_ms']:8.3f} "
                  f"{r['disagree']:8d}", flush=True)
            results.append(dict(G=G, N=N, **r))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / f"warp-tiles-{device_label()[1]}.json").write_text(json.dumps(dict(
            device=device_label()[0], versions=selgrasp.backend.package_versions(), rows=results), indent=1))


if __name__ == "__main__":
    main()
