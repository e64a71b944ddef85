"""Make the per-object masks of the real tabletop frames from the hand-drawn outlines in ``objects.json``.

    .venv/bin/python benchmarks/real_tabletop/make_masks.py [--preview DIR]

Each object's mask is the part of its outline that stands above the table (more than ``ABOVE`` m over the
table's plane, fitted once per frame by RANSAC: over the whole frame, or near ``table_pixel``), its largest
connected piece, holes filled (a bowl's inner bottom is the bowl's), within the outline; objects listed first
win where outlines overlap. The outline keeps the depth's flying pixels off the mask; the plane keeps the table
out of the outline. Writes ``masks/00000N.png`` (uint8, 0 = no object, k = the frame's k-th object) and, with
``--preview``, the masks drawn on the colour images for review by eye. Needs ``../shared/real/tabletop``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw
from scipy import ndimage

from selgrasp.kernels.backproject import backproject
from selgrasp.kernels.plane_fit import ransac_plane
from selgrasp.pipeline import load_observation

HERE = Path(__file__).resolve().parent
FRAMES = HERE.parents[2] / "shared" / "real" / "tabletop"
ABOVE = 0.005  # m over the table's plane: the plane's fit scatters 2-3.5 mm (std) on these frames
TABLE_RADIUS = 0.4  # m: with a table_pixel, the plane is fitted to the points this close to it


def load_frame(name: str):
    return load_observation(FRAMES / f"{name}-color.png", FRAMES / f"{name}-depth.png", FRAMES / "intrinsics.json",
                            1000.0)


def _frame_points(observation) -> tuple[np.ndarray, np.ndarray]:
    """``(H, W, 3)`` camera-frame points (m) and ``(H, W)`` valid depth (0.15-3 m)."""
    points, valid = backproject(observation.depth, observation.K, None, 0.15, 3.0)
    shape = observation.depth.shape
    return np.asarray(points, np.float64).reshape(*shape, 3), np.asarray(valid).reshape(shape)


def table_plane(observation, table_pixel=None) -> np.ndarray:
    """``(4,)`` (n, d): the table's plane in the camera frame, n . p + d > 0 on the camera's side."""
    points, valid = _frame_points(observation)
    fit = points[valid]
    if table_pixel is not None:
        u, v = table_pixel
        fit = fit[np.linalg.norm(fit - points[v, u], axis=1) < TABLE_RADIUS]
    normal, offset, _ = ransac_plane(fit[::2], np.random.default_rng(0), 0.008, iterations=500)
    return np.append(normal, offset)


def table_heights(observation, table_pixel=None) -> tuple[np.ndarray, np.ndarray]:
    """``(H, W)`` height over the table's plane (m) and ``(H, W)`` valid depth."""
    points, valid = _frame_points(observation)
    plane = table_plane(observation, table_pixel)
    return points @ plane[:3] + plane[3], valid


def frame_masks(spec: dict, observation) -> np.ndarray:
    heights, valid = table_heights(observation, spec.get("table_pixel"))
    above = valid & (heights > ABOVE)
    labels = np.zeros(heights.shape, np.uint8)
    for k, obj in enumerate(spec["objects"], start=1):
        outline = Image.new("L", (heights.shape[1], heights.shape[0]), 0)
        ImageDraw.Draw(outline).polygon([tuple(p) for p in obj["outline"]], fill=1)
        inside = np.asarray(outline, bool) & (labels == 0)
        pieces, count = ndimage.label(inside & above)
        if count == 0:
            raise ValueError(f"{obj['name']}: no pixel of its outline stands above the table")
        largest = pieces == 1 + int(np.argmax(np.bincount(pieces.ravel())[1:]))
        labels[ndimage.binary_fill_holes(largest) & inside] = k
    return labels


def preview(observation, labels: np.ndarray, spec: dict) -> Image.Image:
    colours = np.random.default_rng(3).integers(40, 255, (len(spec["objects"]) + 1, 3))
    image = observation.rgb.astype(float)
    on = labels > 0
    image[on] = 0.45 * image[on] + 0.55 * colours[labels[on]]
    edge = on & ~ndimage.binary_erosion(on) | (ndimage.grey_dilation(labels, 3) != ndimage.grey_erosion(labels, 3))
    image[edge] = 255
    picture = Image.fromarray(image.astype(np.uint8)).resize((1280, 960), Image.NEAREST)
    draw = ImageDraw.Draw(picture)
    for k, obj in enumerate(spec["objects"], start=1):
        v, u = np.nonzero(labels == k)
        if len(u):
            draw.text((2 * np.median(u) - 20, 2 * np.median(v)), f"{k} {obj['name']}", fill=(255, 255, 255))
    return picture


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preview", type=Path, help="write the masks drawn on the colour images here")
    args = parser.parse_args()
    if not FRAMES.is_dir():
        raise SystemExit(f"make_masks: the real frames are not here: {FRAMES}")
    frames = json.loads((HERE / "objects.json").read_text())["frames"]
    (HERE / "masks").mkdir(exist_ok=True)
    for name, spec in frames.items():
        observation = load_frame(name)
        labels = frame_masks(spec, observation)
        Image.fromarray(labels).save(HERE / "masks" / f"{name}.png", optimize=True)
        sizes = np.bincount(labels.ravel(), minlength=len(spec["objects"]) + 1)[1:]
        print(f"{name}: {len(sizes)} objects, {sizes.min()}-{sizes.max()} px")
        if args.preview:
            args.preview.mkdir(parents=True, exist_ok=True)
            preview(observation, labels, spec).save(args.preview / f"{name}.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
