"""Stage 9 timings: the learned generator sampling + evaluating (and refining) K grasps, and the antipodal
sampler, on the bundled example scene's cloud (issue 5 target: 1 000 grasps sampled, evaluated and refined in
<= 20 ms on the H100, <= 1 s on the 2-core CPU). Compilation is excluded (first call); the median of
``--repeats`` calls is reported. Weights: the bundled ones when present (timings do not depend on them).

    python benchmarks/bench_generator.py [--candidates 1000] [--out benchmarks/results]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from importlib import resources
from pathlib import Path

import jax
import numpy as np
from _common import device_label  # noqa: E402

import selgrasp  # noqa: E402
from selgrasp.backend import package_versions  # noqa: E402
from selgrasp.config import AntipodalConfig, GraspNetConfig, PipelineConfig  # noqa: E402
from selgrasp.models import AntipodalGenerator  # noqa: E402
from selgrasp.models.graspnet import GraspNet, GraspNetGenerator, ModelConfig, bundled_weights, load_weights  # noqa: E402
from selgrasp.pipeline import load_observation, object_cloud, scene_cloud  # noqa: E402


def _time(fn, repeats: int) -> float:
    jax.block_until_ready(fn())  # compile
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--candidates", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args()
    example = Path(str(resources.files("selgrasp") / "assets" / "example"))
    obs = load_observation(example / "rgb.png", example / "depth.png", example / "intrinsics.json", 1000.0,
                           example / "mask.png")
    config = PipelineConfig.from_yaml(example / "config.yaml")
    points, inliers, normals = object_cloud(obs, config)
    scene_points = scene_cloud(obs, config)
    up = np.array([0.0, -np.sin(0.7), np.cos(0.7)])  # roughly the table's normal; timings do not depend on it
    up /= np.linalg.norm(up)
    plane = np.append(up, -np.min(np.asarray(points)[np.asarray(inliers)] @ up))  # through the object's lowest point
    gripper = selgrasp.load_gripper()
    trained = bundled_weights().is_file()
    model = load_weights() if trained else GraspNet(ModelConfig(), jax.random.key(0))
    key = jax.random.key(0)
    K = args.candidates
    rows = []
    refine = GraspNetConfig().refine_steps
    for name, steps in (("graspnet (sample + evaluate)", 0), (f"graspnet + refinement ({refine} steps)", refine)):
        g = GraspNetGenerator(gripper, GraspNetConfig(num_candidates=K, refine_steps=steps), model)
        extra = dict(scene_points=scene_points, support_plane=plane) if steps else {}
        rows.append((name, _time(lambda g=g, extra=extra: g(key, points, inliers, normals, up, **extra),
                                 args.repeats)))
    antipodal = AntipodalGenerator(gripper, AntipodalConfig(num_candidates=K))
    rows.append(("antipodal", _time(lambda: antipodal(key, points, inliers, normals, up), args.repeats)))
    name, label = device_label()
    info = dict(device=name, jax_backend=jax.default_backend(), date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                versions=package_versions(), candidates=K, scene_points=len(scene_points),
                refine_points=GraspNetConfig().refine_points, weights="bundled" if trained else "untrained",
                ms={n: round(v, 2) for n, v in rows})
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"generator-{label}.json").write_text(json.dumps(info, indent=1))
    print(f"Device: {name} (JAX {jax.default_backend()}); {info['date']}; {K} grasps, scene {len(scene_points)} "
          f"points (refinement sees {info['refine_points']}); weights {info['weights']}")
    print("| generator | ms (median) |\n|---|---:|")
    for n, v in rows:
        print(f"| {n} | {v:.1f} |")


if __name__ == "__main__":
    main()
