"""The canonical frame of an object cloud, grasp control points and the symmetric control-point distance.

``T_canon_camera`` maps camera coordinates (m) to canonical ones (m; the networks divide by ``model.SCALE``):
origin at the centroid of the valid points, z = the support's up-normal, x = the horizontal part of the ray
from the camera to the centroid (the camera sits at the origin of its frame), y = z x x. A cloud seen with any
camera roll looks the same there, and the support is always below.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ...robot.gripper import FINGER_TABLE_SIZE, GripperModel


def canonical_frame(points, valid, support_normal):
    """``T_canon_camera (4, 4)`` for ``points (N, 3)`` camera frame m, ``valid (N,)`` bool and the support's
    up-normal ``support_normal (3,)`` in the camera frame (unit). Works under jit (jnp) and on NumPy arrays."""
    xp = jnp if any(isinstance(a, jnp.ndarray) for a in (points, valid, support_normal)) else np
    w = xp.asarray(valid, points.dtype)[:, None]
    centre = xp.sum(points * w, axis=0) / xp.maximum(xp.sum(w), 1.0)
    z = support_normal / xp.linalg.norm(support_normal)
    ray = centre - xp.dot(centre, z) * z
    # looking straight down the ray has no horizontal part: fall back to the camera's +x made level
    fallback = xp.asarray([1.0, 0.0, 0.0], points.dtype) - z[0] * z
    ray = xp.where(xp.linalg.norm(ray) > 1e-3 * xp.linalg.norm(centre), ray, fallback)
    x = ray / xp.linalg.norm(ray)
    R = xp.stack([x, xp.cross(z, x), z])  # rows: canonical axes in camera coordinates
    T = xp.eye(4, dtype=points.dtype)
    if xp is np:
        T[:3, :3], T[:3, 3] = R, -R @ centre
        return T
    return T.at[:3, :3].set(R).at[:3, 3].set(-R @ centre)


def control_points(gripper: GripperModel) -> np.ndarray:
    """``(6, 3)`` points in the grasp frame (m) that pin a grasp down, as 6-DOF GraspNet's: the base, the
    palm centre, and the inner and outer ends of both pads at full opening (rows 2/4: +x finger, 3/5: -x)."""
    half = gripper.max_width / 2
    offset = np.asarray(gripper.finger_offset(np.array([gripper.max_width])))[0]
    length = gripper.finger_parts[0].extents[2] / 2 if gripper.finger_parts else 0.0
    near, far = offset[2] - length, offset[2] + length
    return np.array([[0, 0, 0], [0, 0, near], [half, 0, near], [-half, 0, near], [half, 0, far], [-half, 0, far]],
                    np.float32)


SWAPPED = np.array([0, 1, 3, 2, 5, 4])  # the control points of the same grasp turned by pi about its approach


def control_point_distance(points_a, points_b):
    """Mean L1 distance between two grasps' control points ``(6, 3)``, the smaller of the two finger
    assignments (the two fingers are interchangeable)."""
    direct = jnp.mean(jnp.sum(jnp.abs(points_a - points_b), axis=-1))
    swapped = jnp.mean(jnp.sum(jnp.abs(points_a - points_b[SWAPPED]), axis=-1))
    return jnp.minimum(direct, swapped)


class PadGeometry(NamedTuple):
    """A gripper's pads, for seating grasps: ``centre (T,)`` m, how far along +z from the base the pads' centre
    lies at T openings evenly spaced over 0..``max_width`` m; ``half_width`` (across y) and ``half_length``
    (along z) of a pad, m."""

    centre: jnp.ndarray
    half_width: float
    half_length: float
    max_width: float


def pad_geometry(gripper: GripperModel) -> PadGeometry:
    """The ``PadGeometry`` of ``gripper`` (a padless gripper: 2 mm pads at its ``tcp_depth``)."""
    widths = np.linspace(0.0, gripper.max_width, FINGER_TABLE_SIZE)
    pad = gripper.finger_parts[0].extents if gripper.finger_parts else np.full(3, 0.002)
    return PadGeometry(jnp.asarray(gripper.pad_depth(widths), jnp.float32), float(pad[1] / 2), float(pad[2] / 2),
                       float(gripper.max_width))


def between_pads(R, t, w, cloud, pads: PadGeometry, scale: float):
    """Where ``cloud (P, 3)`` meets grasps ``R (K, 3, 3)``, ``t (K, 3)``, ``w (K,)`` (openings / max_width),
    coordinates divided by ``scale`` m: ``(local (K, P, 3), band (K, P), nearest (K,), centre (K,))``. local: the
    points in each grasp's frame; band: those between the fingers (within the opening across x, a pad's
    half-width along y); nearest: the band's smallest depth along the approach (inf where the band is empty);
    centre: the pads' centre depth at each opening."""
    local = jnp.einsum("kij,kpi->kpj", R, cloud[None] - t[:, None])  # R^T (p - t)
    band = (jnp.abs(local[..., 0]) < w[:, None] * pads.max_width / scale / 2) \
        & (jnp.abs(local[..., 1]) < pads.half_width / scale)
    nearest = jnp.min(jnp.where(band, local[..., 2], jnp.inf), axis=1)
    centre = jnp.interp(w, jnp.linspace(0.0, 1.0, pads.centre.shape[0]), pads.centre) / scale
    return local, band, nearest, centre
