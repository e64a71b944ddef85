"""Time per grasp in the cell, per object and stage (the paper's Fig. 10), end to end from image to trajectory.

    python benchmarks/bench_cell_timing.py [--seeds 3] [--generator graspnet] [--out DIR]

For each object and seed 0..N-1: the demo up to a planned grasp (``run_demo(execute=False)``: the wrist
camera's views, the bundled segmenter on the GPU when there is one, the pipeline with the printer's frame as
known obstacles), never executed. Untimed first: a run that loads the model and compiles every kernel, and the
pipeline once more with a view's second try's sample size (``demo.resampled``), and on the JAX backend one
collision call for each point bucket a view's scene may land in (``SCENE_POINTS``). Per view: segmentation + the
pipeline's wall time (image to trajectory: its stages and the work between them); per grasp: every view the
demo needed until a grasp had a path (``planning_s``). Prints medians; writes cell-timing-<device>.json/.md/.png.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
from _common import device_label  # noqa: E402

from selgrasp.backend import package_versions, resolve_backend  # noqa: E402
from selgrasp.config import PipelineConfig  # noqa: E402
from selgrasp.experiments.demo import resampled, run_demo  # noqa: E402
from selgrasp.kernels.collision import GRASPS_PER_CALL, check_collisions  # noqa: E402
from selgrasp.pipeline import RobotState, run  # noqa: E402
from selgrasp.pipeline.runner import BETWEEN_STAGES  # noqa: E402
from selgrasp.robot.grippers import load_gripper  # noqa: E402
from selgrasp.shapes import padded_size  # noqa: E402
from selgrasp.sim.objects import OBJECTS  # noqa: E402

GROUPS = {"segmentation": ("segmentation",), "perception (1-8)": ("1 ", "4-5", "6 ", "7 ", "8 "),
          "generation (9)": ("9 ",), "filter (10)": ("10 ",), "collision (11)": ("11 ",),
          "reach + path (12-13)": ("12-13", "13 "), "between stages": (BETWEEN_STAGES,)}


def grouped(timings_ms: dict) -> dict:
    return {g: sum(v for k, v in timings_ms.items() if k.startswith(prefixes)) for g, prefixes in GROUPS.items()}


def figure(table: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.4))
    bottom = [0.0] * len(table)
    for group in GROUPS:
        values = [table[o]["stages_ms"][group] / 1e3 for o in table]
        ax.bar(list(table), values, 0.6, bottom=bottom, label=group)
        bottom = [b + v for b, v in zip(bottom, values, strict=True)]
    ax.set_ylabel("s per view (median)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


SCENE_POINTS = (16_384, 65_536)  # a view's downsampled scene cloud, points (the trials': 35 000-49 000)


def warm_up(generator: str, seed: int) -> None:
    """Load the models and compile every kernel: one demo and, on its last view, the pipeline with a view's
    second try's sample size (stage 9 on, compiled for its own number of candidates); on the JAX backend also
    the collision kernel of a full call for every point bucket in ``SCENE_POINTS`` (a robot's start-up: a
    view whose cloud lands in a bucket the demo did not meet compiles nothing)."""
    demo = run_demo(OBJECTS[0], seed=seed, generator=generator, execute=False)
    plan = demo.plan
    config = plan.config if plan is not None else PipelineConfig()
    if plan is not None and plan.config.seed == PipelineConfig().seed:  # a first try's: compile the second's
        run(demo.observation, resampled(plan.config), RobotState(joints=plan.joints_current))
    if resolve_backend(config.collision.backend) == "jax":
        poses, gripper = np.broadcast_to(np.eye(4), (GRASPS_PER_CALL, 4, 4)), load_gripper(config.gripper)
        low, high = SCENE_POINTS
        for n in sorted({padded_size(n, per_octave=2) for n in range(low, high + 1, 1024)}):
            check_collisions(poses, np.zeros((n, 3)), gripper, None, config.collision.margin, "jax")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--generator", default="graspnet")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args()
    name, label = device_label()
    warm_up(args.generator, args.seeds)
    table, runs = {}, []
    for obj in OBJECTS:
        per_view, per_grasp, stages = [], [], []
        for seed in range(args.seeds):
            result = run_demo(obj, seed=seed, generator=args.generator, execute=False)
            if result.plan is None:
                continue
            timings = {"segmentation": result.segmentation_ms, **result.plan.timings_ms}
            stages.append(grouped(timings))
            per_view.append(sum(timings.values()) / 1e3)
            per_grasp.append(result.planning_s)
            runs.append(dict(object=obj, seed=seed, reason=result.reason, views=result.views,
                             planning_s=result.planning_s, timings_ms=timings))
            print(f"  {obj} seed {seed}: {per_view[-1]:.2f} s per view, {result.planning_s:.2f} s over "
                  f"{result.views} views ({result.reason})", flush=True)  # what a cut-short run still shows
        table[obj] = dict(view_s=statistics.median(per_view), max_view_s=max(per_view),
                          grasp_s=statistics.median(per_grasp), max_grasp_s=max(per_grasp),
                          stages_ms={g: statistics.median(s[g] for s in stages) for g in GROUPS})
    lines = [f"Device: {name}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; collision backend "
             f"{resolve_backend()}; "
             + ", ".join(f"{k} {v}" for k, v in package_versions().items()),
             f"Generator: {args.generator}; seeds 0..{args.seeds - 1}; warm (untimed first: one demo, "
             "the pipeline with the second try's sample size, on the JAX backend a collision call per point "
             "bucket).", "",
             "| object | " + " | ".join(GROUPS) + " | per view (image to trajectory), median / max s "
             "| per grasp (all views tried), median / max s |", "|---|" + "---:|" * (len(GROUPS) + 2)]
    for obj, row in table.items():
        lines.append(f"| {obj} | " + " | ".join(f"{row['stages_ms'][g]:.0f}" for g in GROUPS)
                     + f" | {row['view_s']:.2f} / {row['max_view_s']:.2f} | {row['grasp_s']:.2f} / "
                     f"{row['max_grasp_s']:.2f} |")
    text = "\n".join(lines)
    print(text)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"cell-timing-{label}.md").write_text(text + "\n")
    (out / f"cell-timing-{label}.json").write_text(json.dumps(dict(device=name, versions=package_versions(),
                                                                  table=table, runs=runs), indent=1))
    figure(table, out / f"cell-timing-{label}.png", f"time per view by stage, {name}")


if __name__ == "__main__":
    main()
