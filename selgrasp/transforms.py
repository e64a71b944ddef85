"""Rigid transforms as 4x4 matrices, and the checks every public entry point runs on them.

Convention: ``T_a_b`` maps coordinates in frame b to frame a (``p_a = T_a_b @ p_b``). Everything here works
on NumPy arrays; the kernels have their own (JAX / Warp) copies of the few lines they need.
"""

from __future__ import annotations

import numpy as np

ROTATION_TOLERANCE = 1e-4  # max |R^T R - I| entry accepted as a rigid rotation (float32 poses pass)


def make_transform(rotation: np.ndarray | None = None, translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A 4x4 float64 transform from a (3,3) rotation (default identity) and a (3,) translation in metres."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


def invert_transforms(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms ``(..., 4, 4)`` (uses R^T, so only valid for rigid poses)."""
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(T_a_b: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    """Points ``(..., 3)`` in frame b to frame a with one 4x4 transform ``T_a_b``."""
    return p_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def as_float_array(value, name: str, shape: tuple, allow_empty: bool = False) -> np.ndarray:
    """Validate a real, finite float array with ``shape`` (``-1`` = any length) and return it as float64.

    Raises TypeError for non-numeric dtypes, ValueError for wrong shapes, empty arrays or NaN/inf, each
    naming ``name``, what was expected and what came.
    """
    arr = np.asarray(value)
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise TypeError(f"{name}: expected a real float array, got dtype {arr.dtype}")
    want = "(" + ", ".join("any" if s == -1 else str(s) for s in shape) + ")"
    if arr.ndim != len(shape) or any(s not in (-1, a) for s, a in zip(shape, arr.shape, strict=True)):
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    if arr.size == 0 and not allow_empty:
        raise ValueError(f"{name}: expected a non-empty array of shape {want}, got {arr.shape}")
    arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name}: must be finite, found {arr[tuple(bad)]} at index {tuple(int(i) for i in bad)}")
    return arr


def check_rigid_poses(poses, name: str = "poses") -> np.ndarray:
    """Validate ``(G, 4, 4)`` rigid transforms (orthonormal, det +1, last row 0 0 0 1); return float64."""
    T = as_float_array(poses, name, (-1, 4, 4), allow_empty=True)
    if len(T) == 0:
        return T
    R = T[:, :3, :3]
    err = np.abs(np.einsum("gji,gjk->gik", R, R) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bottom = np.abs(T[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    bad = np.flatnonzero((err > ROTATION_TOLERANCE) | (det < 0) | (bottom > 1e-9))
    if len(bad):
        g = int(bad[0])
        raise ValueError(
            f"{name}: expected rigid transforms (R^T R = I within {ROTATION_TOLERANCE}, det R = +1, last row "
            f"[0 0 0 1]); pose {g} has |R^T R - I| = {err[g]:.2e}, det = {det[g]:.4f}, last row {T[g, 3]}"
        )
    return T
