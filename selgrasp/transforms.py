"""Rigid transforms as 4x4 matrices: validation, inversion, point transforms (NumPy, float64).

Convention: ``T_a_b`` maps coordinates in frame b to frame a (``p_a = T_a_b @ p_b``). The kernels move
points into grasp frames themselves (JAX / Warp / NumPy).
"""

from __future__ import annotations

import numpy as np

ROTATION_TOLERANCE = 1e-4  # max |R^T R - I| entry accepted as a rigid rotation (float32 poses pass)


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


COORDINATE_LIMIT = 1e4  # m: beyond it float32 (the kernels' precision) resolves less than a millimetre


def check_coordinates(arr: np.ndarray, name: str) -> np.ndarray:
    """``arr`` (positions in metres, any shape) unchanged, or a ValueError naming the first value beyond
    +-``COORDINATE_LIMIT`` and its index (a cloud in geographic or millimetre units: move it to a local
    frame in metres)."""
    far = np.abs(arr) > COORDINATE_LIMIT
    if far.any():
        bad = tuple(int(i) for i in np.argwhere(far)[0])
        raise ValueError(f"{name}: expected coordinates within +-{COORDINATE_LIMIT:g} m (float32 keeps "
                         f"millimetres there), found {arr[bad]:g} at index {bad}")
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


def invert_rigid(T) -> np.ndarray:
    """Inverse of rigid transforms ``(..., 4, 4)``: ``T_b_a`` from ``T_a_b``."""
    T = np.asarray(T, dtype=np.float64)
    out = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def transform_points(T_a_b, p_b) -> np.ndarray:
    """``p_a (N, 3)`` = ``T_a_b (4, 4)`` applied to points ``p_b (N, 3)``."""
    T = np.asarray(T_a_b, dtype=np.float64)
    return np.asarray(p_b, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]


def project_points(K, p_camera) -> np.ndarray:
    """``(..., 2)`` pixels (u, v) of ``p_camera (..., 3)`` (camera frame, m) through intrinsics ``K (3, 3)``;
    depths below 1 mm count as 1 mm (a point behind the camera lands far off the image, not at infinity)."""
    K, p = np.asarray(K, np.float64), np.asarray(p_camera, np.float64)
    z = np.maximum(p[..., 2], 1e-3)
    return np.stack([K[0, 0] * p[..., 0] / z + K[0, 2], K[1, 1] * p[..., 1] / z + K[1, 2]], axis=-1)


def check_points(points, name: str = "points") -> np.ndarray:
    """``points (N, 3)`` (N may be 0), finite and within ``COORDINATE_LIMIT``, as float64; errors name
    ``name`` and the index."""
    return check_coordinates(as_float_array(points, name, (-1, 3), allow_empty=True), name)


def check_grasp_poses(poses) -> np.ndarray:
    """``poses (G, 4, 4)`` rigid, their translations within ``COORDINATE_LIMIT``, as float64."""
    poses = check_rigid_poses(poses, "poses")
    check_coordinates(poses[:, :3, 3], "poses' translations")
    return poses


def check_poses_and_points(poses, points) -> tuple[np.ndarray, np.ndarray]:
    """``check_grasp_poses(poses)`` and ``check_points(points)``."""
    return check_grasp_poses(poses), check_points(points)


def quaternion_wxyz(R) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` as (w, x, y, z), MuJoCo's order, of rotation matrices ``R (..., 3, 3)``
    (float64): the largest of |w|, |x|, |y|, |z| from the trace or the diagonal, the others from it (stable
    for any rotation), normalised where rounding left them off unit length: bit for bit MuJoCo's
    ``mju_mat2Quat`` (a model built with either is the same model)."""
    R = np.asarray(R, np.float64)
    m = R.reshape(*R.shape[:-2], 9)
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = np.moveaxis(m, -1, 0)
    with np.errstate(divide="ignore", invalid="ignore"):  # each branch computed everywhere, one kept
        w = 0.5 * np.sqrt(1 + m0 + m4 + m8)
        by_w = np.stack([w, 0.25 * (m7 - m5) / w, 0.25 * (m2 - m6) / w, 0.25 * (m3 - m1) / w], -1)
        x = 0.5 * np.sqrt(1 + m0 - m4 - m8)
        by_x = np.stack([0.25 * (m7 - m5) / x, x, 0.25 * (m1 + m3) / x, 0.25 * (m2 + m6) / x], -1)
        y = 0.5 * np.sqrt(1 - m0 + m4 - m8)
        by_y = np.stack([0.25 * (m2 - m6) / y, 0.25 * (m1 + m3) / y, y, 0.25 * (m5 + m7) / y], -1)
        z = 0.5 * np.sqrt(1 - m0 - m4 + m8)
        by_z = np.stack([0.25 * (m3 - m1) / z, 0.25 * (m2 + m6) / z, 0.25 * (m5 + m7) / z, z], -1)
    q = np.where((m0 + m4 + m8 > 0)[..., None], by_w, np.where(((m0 > m4) & (m0 > m8))[..., None], by_x,
                                                               np.where((m4 > m8)[..., None], by_y, by_z)))
    square = q * q
    norm = np.sqrt((square[..., 0] + square[..., 1]) + (square[..., 2] + square[..., 3]))
    return np.where((np.abs(norm - 1) > 1e-15)[..., None], q * (1 / norm)[..., None], q)  # unit, to rounding
