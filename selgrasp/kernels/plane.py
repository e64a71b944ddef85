"""Gripper against an analytic plane (a table or printer bed the camera cannot see under); jit-compiled.

The gripper's collision parts are polyhedra, so the lowest point of each part relative to a plane is one of
its convex-hull vertices: testing those vertices is exact, not sampled.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..shapes import pad_rows, padded_size
from .sdf_grid import finger_offset


@jax.jit
def plane_clearance(poses, widths, fixed_vertices, finger_vertices, sdf, plane):
    """``(G,)`` metres: height of each gripper's lowest point above ``plane`` (negative: below it).

    poses:           ``(G, 4, 4)`` T_frame_grasp; widths ``(G,)`` metres
    fixed_vertices:  ``(F, 3)`` hull vertices of the fixed parts, grasp frame
    finger_vertices: ``(V, 3)`` hull vertices of the +x finger, finger frame (V may be 0)
    sdf:             the gripper's ``GripperSDF`` (for its finger offset table)
    plane:           ``(4,)`` (n, d): free space is n . p + d > 0 in the poses' frame, |n| = 1
    """
    n, d = plane[:3], plane[3]
    R, t = poses[:, :3, :3], poses[:, :3, 3]
    n_grasp = jnp.einsum("gji,j->gi", R, n, precision="highest")  # the normal in each grasp frame
    height0 = jnp.matmul(t, n, precision="highest") + d  # height of the grasp origin
    lowest = jnp.inf
    if fixed_vertices.shape[0]:
        lowest = jnp.min(jnp.matmul(fixed_vertices, n_grasp.T, precision="highest"), axis=0)
    if finger_vertices.shape[0]:
        offset = finger_offset(jnp, sdf, widths, poses.dtype)  # (G, 3)
        plus = finger_vertices[None] + offset[:, None, :]
        minus = plus * jnp.array([-1.0, 1.0, 1.0])
        fingers = jnp.concatenate([plus, minus], axis=1)
        lowest = jnp.minimum(lowest, jnp.min(jnp.einsum("gvi,gi->gv", fingers, n_grasp, precision="highest"), axis=1))
    return height0 + lowest


def plane_collisions(poses, widths, fixed_vertices, finger_vertices, sdf, plane, margin: float = 0.0):
    """``(G,)`` bool: some gripper point lies below ``plane`` (or within ``margin`` m above it); arguments as
    ``plane_clearance``, NumPy; returns NumPy. G is padded to a power of two: varying G compile few kernels."""
    poses, widths = np.asarray(poses), np.asarray(widths)
    size = padded_size(len(poses))
    clearance = plane_clearance(pad_rows(poses, size, np.eye(4)), pad_rows(widths, size, 0.0), fixed_vertices,
                                finger_vertices, sdf, plane)
    return np.asarray(clearance)[: len(poses)] < margin
