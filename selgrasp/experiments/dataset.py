"""Synthetic instance-segmentation data in the cell (the paper's recipe): each object placed at random on the
bed, rendered from plausible wrist-camera poses in front of the printer (upright and upside down) with
randomised lighting, bed and wall colours and camera noise; COCO annotations (masks as uncompressed RLE,
boxes, classes) from the segmentation render; a seeded 80/20 train/val split.

    write_dataset(out_dir, per_object=150, seed=0)   ->  out_dir/images/*.png, train.json, val.json
"""

from __future__ import annotations

import io
import json
import os
import time
from pathlib import Path

import numpy as np
from PIL import Image

from ..models.segmentation.coco import rle
from ..run_folders import locking
from ..sim.camera import Intrinsics, look_at, render
from ..sim.cell import build_cell, object_poses, settle
from ..sim.objects import OBJECTS, object_mesh
from ..sim.pool import job_runner

CATEGORIES = [{"id": k + 1, "name": name} for k, name in enumerate(OBJECTS)]
RECOLOURED = ("bed", "wall_back", "wall_left", "wall_right", "wall_top", "table")


def _camera_pose(centre: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A wrist-camera pose in front of the printer, 0.3-0.5 m from the object, 5-35 deg below horizontal,
    up to 25 deg to either side, rolled by up to 10 deg, and half of them upside down (the demo looks in with
    the camera turned so that the hand hangs below it)."""
    distance = rng.uniform(0.30, 0.50)
    pitch, yaw = np.radians(rng.uniform(5, 35)), np.radians(rng.uniform(-25, 25))
    roll = np.radians(rng.uniform(-10, 10) + 180.0 * (rng.random() < 0.5))
    eye = centre + distance * np.array([-np.cos(pitch) * np.cos(yaw), -np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
    T = look_at(eye, centre)
    x, y = T[:3, 0].copy(), T[:3, 1].copy()
    T[:3, 0], T[:3, 1] = np.cos(roll) * x + np.sin(roll) * y, -np.sin(roll) * x + np.cos(roll) * y
    return T


def _randomise_look(cell, rng: np.random.Generator) -> None:
    m = cell.model
    for name in RECOLOURED:
        grey = rng.uniform(0.1, 0.9)
        m.geom(name).rgba[:3] = np.clip(grey + rng.normal(0, 0.08, 3), 0, 1)
    for k in range(m.nlight):
        m.light_pos[k] = [rng.uniform(-0.8, -0.2), rng.uniform(-0.5, 0.5), rng.uniform(0.6, 1.4)]
        m.light_diffuse[k] = rng.uniform(0.2, 0.9, 3)
    for body in cell.object_bodies:  # PLA colours
        geoms = np.flatnonzero(m.geom_bodyid == body)
        m.geom_rgba[geoms[0], :3] = rng.uniform(0.05, 1.0, 3)


def _render_image(job) -> tuple[bytes, dict] | None:
    """One scene of the dataset: ``job = (seed, category, k, intrinsics)``; its PNG and annotation (None when
    the object is seen by fewer than 50 pixels), written by the caller (a Ray task's worker may be elsewhere)."""
    seed, category, k, intrinsics = job
    name = OBJECTS[category - 1]
    rng = np.random.default_rng([seed, category, k])  # one stream per image: any order, any process
    cell = build_cell([name], seed=int(rng.integers(1 << 31)))
    settle(cell)
    _randomise_look(cell, rng)
    T_obj = object_poses(cell)[0]
    v = object_mesh(name).vertices @ T_obj[:3, :3].T + T_obj[:3, 3]
    rgbd = render(cell, _camera_pose(0.5 * (v.min(axis=0) + v.max(axis=0)), rng), intrinsics,
                  noise=bool(rng.random() < 0.5), rng=rng)
    mask = rgbd.segmentation == 0
    if mask.sum() < 50:
        return None
    png = io.BytesIO()
    Image.fromarray(rgbd.rgb).save(png, format="png", optimize=True)  # 12 % smaller, to carry
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    box = [int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1)]
    return png.getvalue(), dict(file_name=f"images/{name}_{k:04d}.png", width=mask.shape[1], height=mask.shape[0],
                                category_id=category, bbox=box, area=int(mask.sum()), segmentation=rle(mask))


@locking("out_dir", "make-dataset")
def write_dataset(out_dir, per_object: int = 150, seed: int = 0, intrinsics: Intrinsics | None = None,
                  val_fraction: float = 0.2, workers: int = 1, progress=None,
                  ray: str | None = None) -> dict[str, Path]:
    """Render ``per_object`` images of each of the six objects (one object per scene, as the paper pasted
    one object per image) with ``workers`` processes or a Ray cluster's tasks (``ray``, ``pool.job_runner``;
    the images come back here and are written here); returns the paths of train.json and val.json (COCO).
    ``val_fraction`` in [0, 1]: 1 makes a test set (every image in val.json). The same seed gives the same
    images whatever ``workers``."""
    if not 0.0 <= val_fraction <= 1.0:
        raise ValueError(f"val_fraction: expected a fraction in [0, 1], got {val_fraction}")
    out = Path(out_dir)
    (out / "images").mkdir(parents=True, exist_ok=True)
    jobs = [(seed, category, k, intrinsics) for category in range(1, len(OBJECTS) + 1) for k in range(per_object)]
    images, annotations = [], []
    with job_runner(workers, ray=ray) as run:
        for (_, category, k, _), found in zip(jobs, run(_render_image, jobs), strict=True):
            if progress:
                progress(f"{OBJECTS[category - 1]} {k + 1}/{per_object}")
            if found is None:
                continue
            png, annotation = found
            (out / annotation["file_name"]).write_bytes(png)
            image_id = len(images) + 1
            images.append({"id": image_id, **{key: annotation.pop(key) for key in ("file_name", "width", "height")}})
            annotations.append({"id": image_id, "image_id": image_id, **annotation, "iscrowd": 0})
    order = np.random.default_rng(seed).permutation(len(images))
    n_val = int(round(val_fraction * len(images)))
    info = {"description": "selgrasp make-dataset", "date_created": time.strftime("%Y-%m-%d"), "seed": seed,
            "per_object": per_object, "val_fraction": val_fraction, "renderer": os.environ.get("MUJOCO_GL", "glfw")}
    paths = {}
    for split, chosen in (("val", order[:n_val]), ("train", order[n_val:])):
        ids = {images[i]["id"] for i in chosen}
        coco = {"info": {**info, "split": split}, "images": [im for im in images if im["id"] in ids],
                "categories": CATEGORIES, "annotations": [a for a in annotations if a["image_id"] in ids]}
        paths[split] = out / f"{split}.json"
        paths[split].write_text(json.dumps(coco))
    return paths
