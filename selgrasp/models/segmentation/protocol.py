"""What a segmenter returns, and how the target is chosen among its instances."""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np


class Instances(NamedTuple):
    """M instances found in one H x W image, best first.

    masks:  (M, H, W) bool
    boxes:  (M, 4) float32 pixel box (u_min, v_min, u_max, v_max), inclusive
    labels: (M,) str class names ("object" from a weight-free segmenter)
    scores: (M,) float32 confidence in [0, 1] (1 from a weight-free segmenter)
    """

    masks: np.ndarray
    boxes: np.ndarray
    labels: np.ndarray
    scores: np.ndarray


class Segmenter(Protocol):
    """``segmenter(rgb (H, W, 3) uint8, depth (H, W) m, K (3, 3) px) -> Instances``."""

    def __call__(self, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray) -> Instances: ...


def instances_from_masks(masks: np.ndarray, labels, scores) -> Instances:
    """``Instances`` of ``masks (M, H, W)`` with their boxes computed."""
    masks = np.asarray(masks, bool)
    boxes = np.zeros((len(masks), 4), np.float32)
    for i, m in enumerate(masks):
        v, u = np.nonzero(m)
        boxes[i] = (u.min(), v.min(), u.max(), v.max())
    return Instances(masks, boxes, np.asarray(labels, dtype=str).reshape(len(masks)),
                     np.asarray(scores, np.float32).reshape(len(masks)))


def select_instance(instances: Instances, pixel=None) -> int:
    """Index of the instance whose mask holds ``pixel (u, v)`` (column, row; default the image centre), else of
    the one with a mask pixel nearest to it. Raises ValueError when there is none."""
    masks = np.asarray(instances.masks, bool)
    if masks.ndim != 3 or len(masks) == 0:
        raise ValueError("instances: no instance was found in the image (nothing stands off the support planes)")
    H, W = masks.shape[1:]
    u, v = ((W - 1) / 2, (H - 1) / 2) if pixel is None else (float(pixel[0]), float(pixel[1]))
    if not (0 <= u < W and 0 <= v < H):
        raise ValueError(f"pixel: expected (u, v) inside the {W}x{H} image, got ({u:g}, {v:g})")
    inside = masks[:, int(v), int(u)]
    if inside.any():
        return int(np.flatnonzero(inside)[0])
    nearest = [np.min(np.hypot(*(np.nonzero(m)[::-1] - np.array([[u], [v]])))) for m in masks]
    return int(np.argmin(nearest))
