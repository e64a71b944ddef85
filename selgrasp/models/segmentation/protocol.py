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


def select_by_name(instances: Instances, name: str, classes, min_score: float = 0.5) -> int:
    """Index of the one instance labelled ``name`` (one of ``classes``) scoring at least ``min_score``.
    Raises ValueError naming what was found (labels and scores) when there is none, and when two or more
    distinct ones (masks overlapping less than half) qualify: ambiguous, choose with a pixel instead."""
    if name not in classes:
        raise ValueError(f"target: expected one of {list(classes)}, got {name!r}")
    picked = [k for k in np.argsort(-np.asarray(instances.scores, np.float64), kind="stable")
              if instances.labels[k] == name and instances.scores[k] >= min_score]
    if not picked:
        found = ", ".join(f"{label} {score:.2f}" for label, score in zip(instances.labels, instances.scores,
                                                                           strict=True)) or "nothing"
        raise ValueError(f"target: no {name} scoring >= {min_score:g} in the image (found: {found})")
    best = instances.masks[picked[0]]
    others = [k for k in picked[1:] if (instances.masks[k] & best).sum() < 0.5 * instances.masks[k].sum()]
    if others:
        boxes = "; ".join(f"score {instances.scores[k]:.2f} box {np.round(instances.boxes[k]).astype(int).tolist()}"
                          for k in [picked[0], *others])
        raise ValueError(f"target: {len(others) + 1} {name}s in the image ({boxes}): ambiguous, choose one with "
                         "--target-pixel")
    return int(picked[0])
