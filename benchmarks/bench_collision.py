"""Collision benchmark: every backend and the baselines on a printer-like scene.

    python benchmarks/bench_collision.py [--quick] [--large] [--out benchmarks/results]

Rows: G grasps aimed at the object x N scene points. Each method's first call (compile / module load) is
timed apart from the median of the repeats that follow. Slow methods run on a subset of the grasps (or
grasp by grasp until a time budget is spent) and are extrapolated linearly in G, marked as such. Verdicts
are checked on up to 2 000 grasps per row (fewer at large N) against the exact box geometry: the grid kernels must agree
wherever the nearest point is more than 1.5 mm from the surface, the exact baselines everywhere; "missed /
false": colliding grasps called free and free ones called colliding (against the exact boxes, no band), which
for graspnet-baseline's detector (voxelized cloud, a point-count threshold) is its approximation.
Memory: "peak MB" is the host's resident-set peak above its start during one call (Linux VmHWM); on CUDA,
"GPU MB" is what Warp's pool holds while the resident call's arrays are alive (grids, buckets, inputs),
to compare with ``dense_points_gb``, what one G x N x 3 float32 array of transformed points would take.
Writes results/collision-<device>.json (one record per row and method), a markdown table and two PNGs.
"""

from __future__ import annotations

import argparse
import datetime
import json
import statistics
import time
from pathlib import Path

import baselines  # noqa: E402
import numpy as np
from _common import device_label, warp_cuda  # noqa: E402
from printer_scene import aimed_grasps, scene_points  # noqa: E402

import selgrasp  # noqa: E402
from selgrasp.backend import package_versions  # noqa: E402

TOLERANCE = 0.0015
CHECK_GRASPS, CHECK_PAIRS = 2000, 2e7  # verdicts checked per row: at most this many grasps / grasp x point pairs


def _rss_mb(field: str) -> float:
    for line in open("/proc/self/status"):
        if line.startswith(field):
            return int(line.split()[1]) / 1024
    return float("nan")


def peak_extra_mb(fn) -> float:
    """Peak resident memory above the start while ``fn`` runs, MB (Linux: resets VmHWM first)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return float("nan")
    before = _rss_mb("VmRSS")
    fn()
    return _rss_mb("VmHWM") - before


def gpu_high_water_mb() -> dict:
    """Process-wide device-memory high-water marks (MB) of Warp's pool and JAX's allocator."""
    out = {}
    if warp_cuda():
        import warp as wp

        out["warp"] = wp.get_mempool_used_mem_high("cuda:0") / 2**20
    import jax

    stats = jax.devices()[0].memory_stats() or {}
    if "peak_bytes_in_use" in stats:
        out["jax"] = stats["peak_bytes_in_use"] / 2**20
    return out


def warp_live_mb() -> float:
    """Device memory held in Warp's pool right now (grids, buckets, this row's arrays), MB."""
    import warp as wp

    return wp.get_mempool_used_mem_current("cuda:0") / 2**20


def measure(fn, repeats: int, budget_s: float):
    start = time.perf_counter()
    result = fn()
    first = time.perf_counter() - start
    times: list[float] = []
    while len(times) < repeats and sum(times) < budget_s:
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    run = statistics.median(times) if times else first
    return max(first - run, 0.0), run, result


def methods(gripper, quick: bool) -> dict:
    """name -> (kind, prepare, max grasp x point pairs per call). ``prepare(poses, widths, points)`` does the
    untimed set-up (device-resident copies) and returns the timed call, which returns the verdicts."""
    budget = 2.0 if quick else 8.0

    def plain(fn):
        return lambda P, W, X: (lambda: fn(P, W, X))

    def check(backend):
        return plain(lambda P, W, X: selgrasp.check_collisions(P, X, gripper, W, backend=backend))

    cuda = warp_cuda()
    table = {}
    if "warp" in selgrasp.available_backends():
        table["warp-cuda" if cuda else "warp-cpu"] = ("grid", check("warp"), None)
    if cuda:
        table["warp-cuda-resident"] = ("grid", warp_resident(gripper), None)
    if "warp" in selgrasp.available_backends():  # one thread per grasp and tile of points (the GPU layout)
        table["warp-tiles" + ("-cuda-resident" if cuda else "-cpu")] = (
            "grid", warp_resident(gripper, "cuda:0" if cuda else "cpu", tiled=True), None if cuda else 1e9)
    if "warp" in selgrasp.available_backends():  # the baseline the culled kernel must beat (issue 41)
        import naive_warp

        table["warp-naive-2d" + ("-cuda-resident" if cuda else "-cpu")] = (
            "grid", naive_warp.prepare(gripper, "cuda:0" if cuda else "cpu"), None if cuda else 2e8)
    table["jax"] = ("grid", check("jax"), 4e10 if cuda else 1e8)
    table["jax-resident"] = ("grid", jax_resident(gripper), 4e10 if cuda else 1e8)
    if cuda and "warp" in selgrasp.available_backends():  # what collision_mask and row "jax" run on a GPU
        table["jax-warp-tiles-resident"] = ("grid", jax_resident(gripper, "tiles"), None)
    table["dense-jax"] = ("grid", jax_resident(gripper, "dense"), 4e10 if cuda else 1e8)
    table["numpy-oracle"] = ("grid", check("numpy"), 5e6 if quick else 2e7)
    table["dense-numpy-boxes"] = ("exact", plain(lambda P, W, X: baselines.dense_boxes(gripper, P, W, X)),
                                  1e7 if quick else 5e7)
    for thresh in (0.05, 0.0):  # graspnet-baseline's detector: its default threshold, and any point
        table[f"graspnet-detector-t{thresh:g}"] = (
            "peer", plain(lambda P, W, X, t=thresh: baselines.graspnet_detector(gripper, P, W, X, 0.005, t)),
            None)
    table["open3d-loop"] = ("loop", plain(lambda P, W, X: baselines.open3d_loop(gripper, P, W, X, budget)), None)
    table["trimesh-loop"] = ("loop", plain(lambda P, W, X: baselines.trimesh_loop(gripper, P, W, X, budget / 2)),
                             None)
    return table


def warp_resident(gripper, device: str = "cuda:0", tiled: bool = False):
    """Warp with poses, widths and points already on the device: bucket build + launch (``tiled``: the
    Morton tiles and ``collide_tiles`` instead) + the (G,) verdicts back to the host."""
    import warp as wp

    from selgrasp.kernels._collision_warp import collide
    from selgrasp.kernels.collision import _warp_gripper

    def prepare(P, W, X):
        wg = _warp_gripper(gripper, device)
        poses = wp.array(P.astype(np.float32), dtype=wp.mat44, device=device)
        widths = wp.array(W.astype(np.float32), dtype=float, device=device)
        points = wp.array(X.astype(np.float32), dtype=wp.vec3, device=device)
        bounds = (X.min(axis=0), X.max(axis=0))  # known on the host, as a sensor's workspace would be
        out = wp.zeros(len(P), dtype=wp.int32, device=device)

        def run():
            out.zero_()
            if tiled:
                return wg.collide_tiles(poses, widths, wg.tiles(points, bounds), 0.0, out).numpy().astype(bool)
            return wg.launch(collide, poses, widths, wg.buckets(points, bounds), 0.0, out).numpy().astype(bool)

        return run

    return prepare


def jax_resident(gripper, kernel: str = "culled"):
    """A jitted JAX kernel (what runs inside a caller's ``jax.jit``) on device-resident arrays, (G,) verdicts
    back to the host: ``"culled"`` the pure-JAX kernel (the pairs in the grids' boxes), ``"tiles"`` the Warp
    tiles through Warp's JAX interop (``collision_mask`` on a GPU), ``"dense"`` the distance of every
    grasp x point pair (the kernel before the box cull). Row "jax" is ``check_collisions`` (padding, checks)."""
    import jax
    import jax.numpy as jnp

    from selgrasp.kernels import _collision_jax
    from selgrasp.kernels.collision import _kernel_grids, _tiled_mask

    @jax.jit
    def dense(grids, P, W, X):
        return _collision_jax._per_grasp_blocks(
            lambda p, w: jnp.any(_collision_jax._distances(grids.sdf, p, w, X) < 0.0, axis=-1), P, W, X.shape[0])

    kernels = {"culled": _collision_jax.collision_mask, "dense": dense,
               "tiles": lambda grids, P, W, X: _tiled_mask(grids, P, W, X, jnp.ones(len(X), bool), jnp.float32(0))}

    def prepare(P, W, X):
        args = [jnp.asarray(a, jnp.float32) for a in (P, W, X)]
        return lambda: np.asarray(kernels[kernel](_kernel_grids(gripper), *args))

    return prepare


def run_row(gripper, table, G: int, N: int, repeats: int, quick: bool, oracle=None) -> list[dict]:
    """One row; ``oracle``: the gripper of boxes whose exact geometry judges the verdicts (default ``gripper``;
    for a one-mesh gripper its parts, every grasp then fully open)."""
    oracle = oracle or gripper
    poses, widths = aimed_grasps(G, gripper.tcp_depth, seed=G)
    if oracle is not gripper:
        widths = np.full(G, gripper.max_width)
    points = scene_points(N, seed=N)
    k = int(min(G, CHECK_GRASPS, max(100, CHECK_PAIRS // N)))
    exact = baselines.dense_boxes(oracle, poses[:k], widths[:k], points)
    grown = baselines.dense_boxes(oracle, poses[:k], widths[:k], points, TOLERANCE)
    shrunk = baselines.dense_boxes(oracle, poses[:k], widths[:k], points, -TOLERANCE)
    rows = []
    for name, (kind, prepare, cap) in table.items():
        if kind == "loop" and name == "trimesh-loop" and N > 10_000:
            continue  # the paper's method needs minutes per grasp there; its time is linear in N (Fig. 7)
        sub = G if cap is None else int(max(1, min(G, cap // N)))
        P, W = poses[:sub], widths[:sub]
        reps = 1 if kind == "loop" else repeats
        call = prepare(P, W, points)
        compile_s, run_s, out = measure(call, reps, 2.0 if quick else 10.0)
        if kind == "loop":
            verdicts, per_grasp = out
            run_s, compile_s, done = per_grasp * G, 0.0, len(verdicts)
        else:
            verdicts, done = out, sub
            run_s *= G / sub
        memory = peak_extra_mb(call) if kind != "loop" else float("nan")
        resident = name.startswith("warp") and name.endswith("cuda-resident")
        live = warp_live_mb() if resident else None  # its arrays are still held by call
        m = min(len(verdicts), k)
        v = np.asarray(verdicts[:m], dtype=bool)
        if kind == "grid":
            mismatches = int(np.sum(v & ~grown[:m]) + np.sum(~v & shrunk[:m]))
        else:
            mismatches = int(np.sum(v != exact[:m]))
        missed, false = int(np.sum(~v & exact[:m])), int(np.sum(v & ~exact[:m]))  # against the exact boxes
        rows.append(dict(method=name, kind=kind, G=G, N=N, compile_s=compile_s, run_s=run_s,
                         extrapolated=bool(done < G), grasps_run=int(done), colliding_fraction=float(np.mean(v)),
                         verdicts_checked=m, verdict_mismatches=mismatches, missed=missed, false_hits=false,
                         peak_extra_mb=memory,
                         gpu_high_water_mb=gpu_high_water_mb() if warp_cuda() else {}, warp_live_mb=live,
                         dense_points_gb=G * N * 3 * 4 / 1e9))
        print(f"  {name:18s} G={G:6d} N={N:6d} run {run_s * 1e3:12.2f} ms{' (extrap.)' if done < G else ''}"
              f"  mismatches {mismatches}/{m}", flush=True)
    return rows


def markdown(records: list[dict], device: str, stamp: str, vers: dict) -> str:
    lines = [f"Device: {device}; {stamp}; " + ", ".join(f"{k} {v}" for k, v in vers.items()), "",
             "| method | G | N | compile s | run ms (median) | per grasp us | colliding | verdicts ok |"
             " missed / false | peak MB | GPU MB |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in records:
        ext = " (extrap.)" if r["extrapolated"] else ""
        ok = f"{r['verdicts_checked'] - r['verdict_mismatches']}/{r['verdicts_checked']}"
        lines.append(f"| {r['method']} | {r['G']} | {r['N']} | {r['compile_s']:.2f} | {r['run_s'] * 1e3:.2f}{ext} | "
                     f"{r['run_s'] / r['G'] * 1e6:.2f} | {r['colliding_fraction']:.2f} | {ok} | "
                     f"{r.get('missed', '')} / {r.get('false_hits', '')} | "
                     f"{r['peak_extra_mb']:.0f} | {'' if r['warp_live_mb'] is None else round(r['warp_live_mb'])} |")
    return "\n".join(lines)


def ratios(records: list[dict], G: int = 10_000, N: int = 10_000) -> str:
    at = {r["method"]: r["run_s"] for r in records if r["G"] == G and r["N"] == N}
    ours = {m: t for m, t in at.items() if m.startswith(("warp", "jax"))}
    if not ours:
        return ""
    best = min(ours, key=ours.get)
    out = [f"At G={G}, N={N}: best backend {best} {ours[best] * 1e3:.2f} ms"]
    for base in ("open3d-loop", "trimesh-loop", "dense-numpy-boxes"):
        if base in at:
            out.append(f"  {at[base] / ours[best]:,.0f}x faster than {base} ({at[base]:.2f} s)")
    return "\n".join(out)


def plots(records: list[dict], path_stem: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    names = sorted({r["method"] for r in records})
    Gs = sorted({r["G"] for r in records})
    Ns = sorted({r["N"] for r in records})
    g_fix = 1000 if 1000 in Gs else Gs[-1]
    n_fix = 10_000 if 10_000 in Ns else Ns[-1]
    for name in names:
        rs = sorted((r for r in records if r["method"] == name and r["G"] == g_fix), key=lambda r: r["N"])
        if rs:
            axes[0].loglog([r["N"] for r in rs], [r["run_s"] / r["G"] for r in rs], "o-", label=name)
        rs = sorted((r for r in records if r["method"] == name and r["N"] == n_fix), key=lambda r: r["G"])
        if rs:
            axes[1].loglog([r["G"] for r in rs], [r["run_s"] for r in rs], "o-", label=name)
    axes[0].axhline(0.8, color="grey", ls=":", label="paper, 10k points (Fig. 7)")
    axes[0].set(xlabel="scene points N", ylabel="seconds per grasp", title=f"time per grasp vs N (G={g_fix})")
    axes[1].set(xlabel="grasps G", ylabel="seconds (all grasps)", title=f"time vs G (N={n_fix})")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(f"{path_stem}.png", dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small rows, short budgets (about a minute)")
    parser.add_argument("--large", action="store_true", help="add G = N = 100 000 (GPU)")
    parser.add_argument("--only", default="", help="comma-separated methods to run (default: all)")
    parser.add_argument("--sizes", default="", help="comma-separated GxN rows instead of the default grid")
    parser.add_argument("--one-mesh", action="store_true",
                        help="the 2F-140 as one mesh (its parts fully open, merged: GripperModel.from_mesh), every "
                             "grasp fully open, judged by the parts' exact boxes (run with --only our backends)")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    parser.add_argument("--warp-tuning", default="",
                        help="'fixed_cube,finger_cube,bucket_fraction' for the Warp kernel (bench_warp_variants)")
    args = parser.parse_args()
    if args.warp_tuning:
        from selgrasp.kernels import _collision_warp_gripper as tuned

        fixed, finger, fraction = (float(c) for c in args.warp_tuning.split(","))
        tuned.SPHERE_CUBES = dict.fromkeys(tuned.SPHERE_CUBES, (fixed, finger))
        tuned.BUCKET_FRACTION = dict.fromkeys(tuned.BUCKET_FRACTION, fraction)
        print(f"Warp tuning: sphere cubes {(fixed, finger)} m, bucket side {fraction} x the largest radius")
    gripper = oracle = selgrasp.load_gripper()
    if args.one_mesh:
        import trimesh

        gripper = selgrasp.GripperModel.from_mesh(
            trimesh.util.concatenate(oracle.collision_parts()), oracle.max_width, oracle.tcp_depth,
            name="robotiq_2f140_one_mesh", voxel_size=oracle.voxel_size, band=oracle.band)
    gripper.sdf()  # build / load the grids outside the timings
    table = methods(gripper, args.quick)
    if args.only:
        table = {k: v for k, v in table.items() if k in args.only.split(",")}
    Gs, Ns = ([100, 1000], [1000, 10_000]) if args.quick else ([100, 1000, 10_000], [1000, 10_000, 100_000])
    sizes = sorted(((g, n) for g in Gs for n in Ns), key=lambda s: (s[0] + s[1], s))
    if args.large:
        sizes.append((100_000, 100_000))
    if args.sizes:
        sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    device, label = device_label()
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    vers = package_versions()
    print(f"collision benchmark on {device}")
    records = []
    for G, N in sizes:
        for r in run_row(gripper, table, G, N, repeats=5 if args.quick else 7, quick=args.quick, oracle=oracle):
            records.append(dict(benchmark="collision", device=device, backend=r["method"], date=stamp,
                                versions=vers, **r))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = out / f"collision-{label}{'-one-mesh' if args.one_mesh else ''}{'-quick' if args.quick else ''}"
    Path(f"{stem}.json").write_text(json.dumps(records, indent=1))
    table_md = markdown(records, device, stamp, vers)
    Path(f"{stem}.md").write_text(table_md + "\n\n" + ratios(records) + "\n")
    plots(records, stem)
    print()
    print(table_md)
    print(ratios(records))
    print(f"wrote {stem}.json, .md, .png")


if __name__ == "__main__":
    main()
