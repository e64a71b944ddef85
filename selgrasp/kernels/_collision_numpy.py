"""NumPy float64 collision kernels: the oracle for tests and the honest dense baseline.

Every point is moved into every grasp frame (chunks of grasps bound the memory) and looked up in the
gripper's grids, exactly as the JAX kernels do, in float64.
"""

from __future__ import annotations

import numpy as np

from ..types import GripperSDF
from .sdf_grid import gripper_distance

_CHUNK_ELEMENTS = 1 << 21  # grasp x point pairs per chunk (~150 MB of float64 temporaries)


def point_distances(sdf: GripperSDF, poses: np.ndarray, widths: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Signed distance ``(G, N)`` (metres) of ``points (N, 3)`` (world) to each gripper ``poses (G, 4, 4)``
    (``T_world_grasp``) opened to ``widths (G,)``."""
    p_grasp = np.einsum("gnj,gji->gni", points[None] - poses[:, None, :3, 3], poses[:, :3, :3])
    return gripper_distance(np, sdf, p_grasp, widths, np.float64)


def _chunks(G: int, N: int):
    step = max(1, _CHUNK_ELEMENTS // max(N, 1))
    return (slice(i, i + step) for i in range(0, G, step))


def collision_mask(sdf, poses, widths, points, margin: float) -> np.ndarray:
    """``(G,)`` bool: True where some point lies closer than ``margin`` to (or inside) the gripper."""
    out = np.zeros(len(poses), dtype=bool)
    for c in _chunks(len(poses), len(points)):
        out[c] = (point_distances(sdf, poses[c], widths[c], points) < margin).any(axis=1)
    return out


def penetration_cost(sdf, poses, widths, points, margin: float) -> np.ndarray:
    """``(G,)`` sum over points of ``max(margin - distance, 0)^2`` (m^2)."""
    out = np.zeros(len(poses))
    for c in _chunks(len(poses), len(points)):
        out[c] = (np.maximum(margin - point_distances(sdf, poses[c], widths[c], points), 0.0) ** 2).sum(axis=1)
    return out
