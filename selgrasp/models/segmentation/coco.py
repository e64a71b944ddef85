"""COCO files as ``selgrasp make-dataset`` writes them: uncompressed run-length encoded masks, split paths, info."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def split_path(data, split: str) -> Path:
    """``data/<split>.json``, a make-dataset split; FileNotFoundError saying how to make one when missing."""
    path = Path(data) / f"{split}.json"
    if not path.is_file():
        raise FileNotFoundError(f"data: {path} not found (make one with selgrasp make-dataset --out {data})")
    return path


def dataset_info(data, split: str = "train") -> dict | None:
    """The split's COCO ``info`` (make-dataset's seed, images per object, renderer, date); None if it has none."""
    return json.loads(split_path(data, split).read_text()).get("info")


def rle(mask: np.ndarray) -> dict:
    """COCO uncompressed RLE of a (H, W) bool mask: run lengths over the column-major pixels, first of 0s."""
    flat = np.asarray(mask, bool).flatten(order="F")
    change = np.flatnonzero(np.diff(flat.astype(np.int8))) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    counts = np.diff(bounds).tolist()
    if flat[0]:
        counts = [0, *counts]
    return {"size": list(mask.shape), "counts": counts}


def decode_rle(encoded: dict) -> np.ndarray:
    """The (H, W) bool mask of an uncompressed RLE (``rle``'s inverse)."""
    h, w = encoded["size"]
    values = np.zeros(h * w, bool)
    position, value = 0, False
    for run in encoded["counts"]:
        values[position:position + run] = value
        position, value = position + run, not value
    return values.reshape((h, w), order="F")
