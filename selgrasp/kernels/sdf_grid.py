"""Gripper signed distance from its grids: trilinear lookups, written once for NumPy and jax.numpy.

``xp`` is the array module (``numpy`` for the float64 oracle, ``jax.numpy`` for the differentiable
kernels). Lookups are defined everywhere: outside a grid box the value is the value at the nearest point
of the box plus the distance to it, with a norm that is safe to differentiate at zero.
"""

from __future__ import annotations

import numpy as np

from ..types import GripperSDF, SDFGrid


def safe_norm(xp, v):
    """``|v|`` over the last axis with a zero (not NaN) gradient at ``v = 0``."""
    sq = xp.sum(v * v, axis=-1)
    positive = sq > 0
    return xp.where(positive, xp.sqrt(xp.where(positive, sq, 1.0)), 0.0)


def grid_box(xp, grid: SDFGrid, dtype):
    """The grid's box in its own frame: its lowest and highest node, ``(3,)`` metres each."""
    lo = xp.asarray(grid.origin, dtype)
    return lo, lo + (xp.asarray(grid.values.shape, dtype) - 1) * xp.asarray(grid.voxel_size, dtype)


def grid_lookup(xp, grid: SDFGrid, p, dtype):
    """Signed distance at points ``p (..., 3)`` (grid frame, metres) -> ``(...)`` metres."""
    values = grid.values.astype(dtype)
    h = xp.asarray(grid.voxel_size, dtype)
    upper = xp.asarray(values.shape, dtype) - 1
    u = (p - xp.asarray(grid.origin, dtype)) / h
    uc = xp.clip(u, 0.0, upper)
    outside = safe_norm(xp, u - uc) * h
    i0 = xp.minimum(xp.floor(uc), upper - 1)
    f = uc - i0
    i0 = i0.astype(xp.int32)
    ix, iy, iz = i0[..., 0], i0[..., 1], i0[..., 2]
    fx, fy, fz = f[..., 0], f[..., 1], f[..., 2]

    def lerp_z(a, b):
        return values[a, b, iz] * (1 - fz) + values[a, b, iz + 1] * fz

    def lerp_yz(a):
        return lerp_z(a, iy) * (1 - fy) + lerp_z(a, iy + 1) * fy

    return lerp_yz(ix) * (1 - fx) + lerp_yz(ix + 1) * fx + outside


def finger_offset(xp, sdf: GripperSDF, widths, dtype):
    """Origin ``(..., 3)`` of the +x finger frame in the grasp frame at ``widths (...)``, metres."""
    table = xp.asarray(sdf.finger_offsets, dtype)
    last = table.shape[0] - 1
    t = xp.clip(widths / xp.asarray(sdf.max_width, dtype), 0.0, 1.0) * last
    i0 = xp.minimum(xp.floor(t), last - 1)
    f = (t - i0)[..., None]
    i0 = i0.astype(xp.int32)
    return table[i0] * (1 - f) + table[i0 + 1] * f


def gripper_distance(xp, sdf: GripperSDF, p_grasp, widths, dtype):
    """Signed distance (metres, negative inside) of points ``p_grasp (..., N, 3)`` in the grasp frame to
    the gripper opened to ``widths (...)``: min over the fixed grid and both (mirrored) fingers."""
    offset = finger_offset(xp, sdf, widths, dtype)[..., None, :]
    mirror = xp.asarray([-1.0, 1.0, 1.0], dtype)
    d_fixed = grid_lookup(xp, sdf.fixed, p_grasp, dtype)
    d_plus = grid_lookup(xp, sdf.finger, p_grasp - offset, dtype)
    d_minus = grid_lookup(xp, sdf.finger, p_grasp * mirror - offset, dtype)
    return xp.minimum(d_fixed, xp.minimum(d_plus, d_minus))


def lipschitz(grid: SDFGrid) -> float:
    """A Lipschitz constant of the grid's trilinear look-up (m/m): along each axis it is at most the largest
    node difference over a voxel, so overall at most the norm of those three."""
    values = np.asarray(grid.values, np.float64)
    steepest = [np.abs(np.diff(values, axis=a)).max(initial=0.0) for a in range(3)]
    return float(np.linalg.norm(steepest) / float(grid.voxel_size)) * 1.001  # float32 rounding
