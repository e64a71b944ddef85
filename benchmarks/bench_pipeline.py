"""Whole `selgrasp plan` pipeline, per stage, at 640x480 and 1280x720 with 2 000 candidates.

    python benchmarks/bench_pipeline.py [--out DIR] [--scenes DIR] [--reps 5] [--backends auto,jax]

Scenes are the ray-cast tabletop of selgrasp.sim.synthetic (rendered here with Open3D, or loaded from
``--scenes`` where ``--save-scenes`` wrote them, for machines without Open3D). Every timed run is warm: one
untimed run first compiles every kernel; the process start is never counted. Also times the stage-10 filter
and UR5 IK over 10 000 grasps. Prints a table; writes pipeline-<device>.json/.md/.png.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from _common import device_label  # noqa: E402

from selgrasp.backend import package_versions  # noqa: E402
from selgrasp.config import CollisionConfig, PipelineConfig  # noqa: E402
from selgrasp.kernels.orientation import stage10_mask  # noqa: E402
from selgrasp.pipeline import RobotState, run  # noqa: E402
from selgrasp.robot import ur5  # noqa: E402
from selgrasp.robot.mount import HandEyeMount  # noqa: E402
from selgrasp.types import Observation  # noqa: E402

SIZES = {"640x480": ((480, 640), None),
         "1280x720": ((720, 1280), dict(fx=924.6, fy=924.3, cx=640.0, cy=360.0))}  # the 640 colour K x 1.5


def scenes(directory: str | None, save: str | None) -> dict[str, dict]:
    out = {}
    for name, (size, intrinsics) in SIZES.items():
        path = Path(directory or ".", f"scene-{name}.npz")
        if directory and path.is_file():
            with np.load(path) as d:
                out[name] = {k: d[k] for k in d.files}
            continue
        from selgrasp.sim.synthetic import render

        s = render(size=size, intrinsics=intrinsics)
        out[name] = dict(rgb=s["rgb"], depth=s["depth"], K=s["K"], mask=s["masks"]["cylinder"], joints=s["joints"])
        if save:
            Path(save).mkdir(parents=True, exist_ok=True)
            np.savez_compressed(Path(save, f"scene-{name}.npz"), **out[name])
    return out


def time_plan(scene: dict, backend: str, reps: int) -> dict:
    obs = Observation(scene["rgb"], scene["depth"], scene["K"].astype(np.float32), scene["mask"])
    config = PipelineConfig(collision=CollisionConfig(backend=backend, plane=(0.0, 0.0, 1.0, 0.0), plane_frame="base"))
    state = RobotState(joints=scene["joints"])
    start = time.perf_counter()
    result = run(obs, config, state)  # compiles
    first = time.perf_counter() - start
    totals, stages = [], {}
    for _ in range(reps):
        start = time.perf_counter()
        result = run(obs, config, state)
        totals.append(1e3 * (time.perf_counter() - start))
        for k, v in result.timings_ms.items():
            stages.setdefault(k, []).append(v)
    return dict(first_run_s=first, total_ms=statistics.median(totals), stages_ms={k: statistics.median(v)
                for k, v in stages.items()}, counts=result.counts, chosen=result.chosen)


def time_filter_and_ik(reps: int, G: int = 10_000) -> dict:
    """Stage 10 and IK (grasp pose only, and pre-grasp + grasp + lift) over G grasps."""
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (G, 6))
    mount = HandEyeMount()
    T_flange = np.asarray(ur5.fk(q), np.float64)
    poses = (T_flange @ mount.T_flange_gripper).astype(np.float32)  # reachable grasps, base frame
    scores = rng.uniform(0, 1, G).astype(np.float32)
    valid = np.ones(G, bool)
    R_current = jnp.asarray(np.eye(3), jnp.float32)
    T_gripper_flange = jnp.asarray(np.linalg.inv(mount.T_flange_gripper), jnp.float32)
    q_now = jnp.asarray(q[0], jnp.float32)
    poses_d, scores_d, valid_d = jnp.asarray(poses), jnp.asarray(scores), jnp.asarray(valid)

    def filter_and_ik(n_targets):
        keep = stage10_mask(valid_d, scores_d, poses_d, R_current, 0.8, np.radians(60), np.pi)[0]
        out = [keep]
        q_prev = jnp.broadcast_to(q_now, (G, 6))
        for _ in range(n_targets):
            sol, ok = ur5.ik(poses_d @ T_gripper_flange, q_near=q_prev)
            q_prev, found, _ = ur5.closest(sol, ok, q_prev)
            out.append(found)
        return jax.block_until_ready(out)

    result = {}
    for n in (1, 3):
        filter_and_ik(n)
        times = []
        for _ in range(reps):
            start = time.perf_counter()
            found = filter_and_ik(n)
            times.append(1e3 * (time.perf_counter() - start))
        result[f"filter_ik_x{n}_ms"] = statistics.median(times)
        result[f"reachable_x{n}"] = float(np.mean(np.asarray(found[1])))
    return result


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    parser.add_argument("--scenes", help="folder with scene-*.npz to load (written by --save-scenes)")
    parser.add_argument("--save-scenes", help="write the rendered scenes here")
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--backends", default="auto,jax", help="collision backends to time the pipeline with")
    args = parser.parse_args()
    name, label = device_label()
    data = scenes(args.scenes, args.save_scenes)
    records = []
    for size, scene in data.items():
        for backend in args.backends.split(","):
            r = time_plan(scene, backend, args.reps)
            records.append(dict(benchmark="pipeline", device=name, size=size, backend=backend, **r))
            print(f"{size:9s} backend {backend:5s}: plan {r['total_ms']:8.1f} ms (first run {r['first_run_s']:.1f} s),"
                  f" {r['counts']['grasps_generated']} generated -> {r['counts'].get('grasps_reachable')} reachable",
                  flush=True)
    ik = time_filter_and_ik(args.reps)
    print(f"stage 10 + IK over 10 000 grasps: {ik['filter_ik_x1_ms']:.1f} ms (grasp pose), "
          f"{ik['filter_ik_x3_ms']:.1f} ms (pre-grasp, grasp, lift)")
    info = dict(device=name, date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), versions=package_versions(),
                jax_devices=[str(d) for d in jax.devices()], runs=records, filter_and_ik=ik)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"pipeline-{label}.json").write_text(json.dumps(info, indent=1))
    stages = list(records[0]["stages_ms"])
    header = "| stage | " + " | ".join(f"{r['size']} {r['backend']}" for r in records) + " |"
    lines = [f"Device: {name}; {info['date']}; " + ", ".join(f"{k} {v}" for k, v in info["versions"].items()), "",
             header, "|---|" + "---:|" * len(records)]
    for s in stages:
        lines.append(f"| {s} | " + " | ".join(f"{r['stages_ms'].get(s, float('nan')):.1f}" for r in records) + " |")
    lines.append("| **whole plan (wall, warm)** | " + " | ".join(f"**{r['total_ms']:.0f}**" for r in records) + " |")
    lines += ["", f"Stage 10 + UR5 IK over 10 000 grasps: {ik['filter_ik_x1_ms']:.1f} ms (grasp pose only), "
              f"{ik['filter_ik_x3_ms']:.1f} ms (pre-grasp, grasp and lift)."]
    table = "\n".join(lines)
    (out / f"pipeline-{label}.md").write_text(table + "\n")
    _plot(records, out / f"pipeline-{label}.png", name)
    print("\n" + table)


def _plot(records, path: Path, device: str) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    stages = list(records[0]["stages_ms"])
    fig, ax = plt.subplots(figsize=(9, 3 + 0.3 * len(records)))
    left = np.zeros(len(records))
    labels = [f"{r['size']} {r['backend']}" for r in records]
    for s in stages:
        v = np.array([r["stages_ms"].get(s, 0.0) for r in records])
        ax.barh(labels, v, left=left, label=s)
        left += v
    ax.set_xlabel("ms (warm)")
    ax.set_title(f"selgrasp plan per stage, 2 000 candidates: {device}", fontsize=9)
    ax.legend(fontsize=6, loc="lower right")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    main()
