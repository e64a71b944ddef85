"""The weight-free segmenter on rendered printer scenes: mask quality against the simulator's truth, and time.

    python benchmarks/bench_segmentation.py [--seeds 3] [--out DIR]

For each of the six objects and seeds 0..N-1: the object at its seeded place on the bed, the demo's first two
views (D435 noise), ``GeometricSegmenter`` and ``select_instance`` at the true mask's innermost pixel (the
farthest from its border: where a user would click). Prints the IoU
and precision per object and writes segmentation-<device>.json / .md.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from _common import device_label  # noqa: E402
from scipy import ndimage

from selgrasp.backend import package_versions  # noqa: E402
from selgrasp.experiments.demo import VIEW_OFFSETS  # noqa: E402
from selgrasp.models.segmentation import GeometricSegmenter, select_instance  # noqa: E402
from selgrasp.sim.camera import look_at, render  # noqa: E402
from selgrasp.sim.cell import build_cell, object_poses, settle  # noqa: E402
from selgrasp.sim.objects import OBJECTS, object_mesh  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args()
    name, label = device_label()
    segmenter, records = GeometricSegmenter(), []
    for obj in OBJECTS:
        for seed in range(args.seeds):
            cell = build_cell([obj], seed=seed)
            settle(cell)
            T = object_poses(cell)[0]
            vertices = object_mesh(obj).vertices @ T[:3, :3].T + T[:3, 3]
            centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
            for view, offset in enumerate(VIEW_OFFSETS[:2]):
                rgbd = render(cell, look_at(centre + offset, centre), noise=True, rng=np.random.default_rng(seed))
                truth = rgbd.segmentation == 0
                start = time.perf_counter()
                instances = segmenter(rgbd.rgb, rgbd.depth, rgbd.K)
                ms = 1e3 * (time.perf_counter() - start)
                v, u = np.unravel_index(np.argmax(ndimage.distance_transform_edt(truth)), truth.shape)
                mask = instances.masks[select_instance(instances, (u, v))]
                records.append(dict(object=obj, seed=seed, view=view, instances=len(instances.masks), ms=ms,
                                    iou=float((mask & truth).sum() / (mask | truth).sum()),
                                    precision=float((mask & truth).sum() / mask.sum())))
    info = dict(device=name, date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), versions=package_versions(),
                config=vars(segmenter.config), records=records)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"segmentation-{label}.json").write_text(json.dumps(info, indent=1))
    lines = [f"Device: {name}; {info['date']}; " + ", ".join(f"{k} {v}" for k, v in info["versions"].items()), "",
             "| object | views | mean IoU | min IoU | mean precision | ms per image |",
             "|---|---:|---:|---:|---:|---:|"]
    for obj in [*OBJECTS, None]:
        mine = [r for r in records if obj is None or r["object"] == obj]
        lines.append(f"| {obj or 'all'} | {len(mine)} | {np.mean([r['iou'] for r in mine]):.3f} | "
                     f"{min(r['iou'] for r in mine):.3f} | {np.mean([r['precision'] for r in mine]):.3f} | "
                     f"{np.median([r['ms'] for r in mine]):.0f} |")
    table = "\n".join(lines)
    (out / f"segmentation-{label}.md").write_text(table + "\n")
    print(table)


if __name__ == "__main__":
    main()
