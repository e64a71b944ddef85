"""The differentiable path against the check (issue 41): ``penetration_cost`` and ``jax.value_and_grad`` of
it, jitted, beside ``collision_mask`` on the same inputs and backend (JAX), on the printer scene.

    python benchmarks/bench_cost_grad.py [--sizes 256x10000,1000x10000] [--out benchmarks/results]

Inputs are JAX arrays on the default device (no padding, no checks); margin 1 cm for the cost, 0 for the
check. Each row: the compile of the first call apart, then the best of ``--repeats`` warm calls (this CPU is
shared: the best is the least disturbed). Writes ``cost-grad-<device>.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
from _common import device_label  # noqa: E402
from printer_scene import aimed_grasps, scene_points  # noqa: E402

import selgrasp  # noqa: E402
from selgrasp.backend import package_versions  # noqa: E402

MARGIN = 0.01


def timed(fn, args, repeats: int) -> tuple[float, float]:
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - start
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - start)
    return first - best, best


def row(gripper, grids, G: int, N: int, repeats: int) -> dict:
    poses, widths = aimed_grasps(G, gripper.tcp_depth, seed=G)
    points = scene_points(N, seed=N)
    P, W, X = (jnp.asarray(a, jnp.float32) for a in (poses, widths, points))
    calls = {
        "collision_mask": jax.jit(lambda P, W, X: selgrasp.collision_mask(grids, P, W, X)),
        "penetration_cost": jax.jit(lambda P, W, X: selgrasp.penetration_cost(P, X, gripper, W, MARGIN)),
        "value_and_grad (poses, widths)": jax.jit(jax.value_and_grad(
            lambda P, W, X: selgrasp.penetration_cost(P, X, gripper, W, MARGIN).sum(), argnums=(0, 1))),
        "value_and_grad (poses, widths, points)": jax.jit(jax.value_and_grad(
            lambda P, W, X: selgrasp.penetration_cost(P, X, gripper, W, MARGIN).sum(), argnums=(0, 1, 2))),
    }
    out = dict(G=G, N=N, margin=MARGIN)
    for name, fn in calls.items():
        compile_s, run_s = timed(fn, (P, W, X), repeats)
        out[name] = dict(compile_s=compile_s, run_s=run_s)
        print(f"  G={G:6d} N={N:6d} {name:40s} {run_s * 1e3:9.1f} ms (compile {compile_s:.1f} s)", flush=True)
    return out


def markdown(rows: list[dict], device: str, stamp: str) -> str:
    names = [k for k in rows[0] if k not in ("G", "N", "margin")]
    lines = [f"Device: {device}; {stamp}", "", "| G | N | " + " | ".join(names) + " | grad / check |",
             "|---:|---:|" + "---:|" * (len(names) + 1)]
    for r in rows:
        ratio = r["value_and_grad (poses, widths)"]["run_s"] / r["collision_mask"]["run_s"]
        lines.append(f"| {r['G']} | {r['N']} | " + " | ".join(f"{r[n]['run_s'] * 1e3:.1f} ms" for n in names)
                     + f" | {ratio:.1f}x |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="256x10000,1000x10000")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args()
    gripper = selgrasp.load_gripper()
    grids = selgrasp.gripper_grids(gripper)
    device, label = device_label()
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    print(f"cost and gradient benchmark on {device} (JAX {jax.default_backend()})")
    rows = [row(gripper, grids, *(int(v) for v in s.split("x")), args.repeats) for s in args.sizes.split(",")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = out / f"cost-grad-{label}"
    Path(f"{stem}.json").write_text(json.dumps(dict(device=device, date=stamp, versions=package_versions(),
                                                    rows=rows), indent=1))
    table = markdown(rows, device, stamp)
    Path(f"{stem}.md").write_text(table + "\n")
    print()
    print(table)
    print(f"wrote {stem}.json, .md")


if __name__ == "__main__":
    main()
