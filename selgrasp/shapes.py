"""Padded sizes for jit-compiled kernels called eagerly on ever-changing sizes (a planner's batches, a new
view's cloud): each size padded up to a bucket compiles one kernel per bucket instead of one per size."""

from __future__ import annotations

import numpy as np


def padded_size(n: int, per_octave: int = 1) -> int:
    """The smallest ``m >= n`` of the form ``k * 2**e`` with ``per_octave <= k < 2 * per_octave`` (a power of
    two when ``per_octave`` is 1; at most ``1 / per_octave`` of padding); ``per_octave`` a power of two."""
    if per_octave < 1 or per_octave & (per_octave - 1):
        raise ValueError(f"per_octave: expected a power of two >= 1, got {per_octave}")
    if n <= per_octave:
        return per_octave
    step = 1 << (n.bit_length() - per_octave.bit_length())
    return -(-n // step) * step


def pad_rows(a: np.ndarray, size: int, fill) -> np.ndarray:
    """``a`` with rows equal to ``fill`` (broadcast to a row) appended up to ``size`` rows; ``a``'s dtype."""
    return np.concatenate([a, np.broadcast_to(np.asarray(fill, a.dtype), (size - len(a),) + a.shape[1:])])
