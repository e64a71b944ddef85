"""Is the UR5's arm clear of obstacle points at given joints? (the hand has its own check: the engine)

The links from the shoulder on are capsules between consecutive DH origins (``ur5.joint_origins``) of radii
``ur5.LINK_RADII``, the arm the simulated cell builds (``selgrasp.sim.arm``; the base column, fixed over the
table, is left out). Each capsule is covered by spheres on its axis at most
half its radius apart; a sphere's query radius sqrt((r + margin)^2 + (spacing / 2)^2) makes the test
conservative: every point within ``margin`` of a capsule is found (and some a little farther).
The points go into a k-d tree once; one call tests many joint configurations at once.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from . import ur5


def _axis_samples() -> tuple[np.ndarray, ...]:
    """For every sphere: its link, its position along the link (0 at the link's start, 1 at its end), its
    radius and the spacing of its link's spheres (m), from the DH link lengths."""
    link, where, radius, spacing = [], [], [], []
    for k, r in enumerate(ur5.LINK_RADII):
        if k == 0:
            continue
        length = np.hypot(ur5.DH_A[k], ur5.DH_D[k])
        n = int(np.ceil(length / (r / 2))) + 1
        link += [k] * n
        where += list(np.linspace(0.0, 1.0, n))
        radius += [r] * n
        spacing += [length / (n - 1)] * n
    return np.array(link), np.array(where), np.array(radius), np.array(spacing)


_LINK, _WHERE, _RADIUS, _SPACING = _axis_samples()


class ArmClearance:
    """``points (M, 3)``: obstacles in the robot's base frame, m; ``margin``: the clearance asked for, m."""

    def __init__(self, points, margin: float):
        points = np.asarray(points, np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
            raise ValueError(f"points: expected (M, 3) finite points in metres, got shape {points.shape}")
        if margin < 0:
            raise ValueError(f"margin: expected >= 0 m, got {margin}")
        self.tree = cKDTree(points) if len(points) else None
        self.query_radius = np.sqrt((_RADIUS + margin) ** 2 + (_SPACING / 2) ** 2)  # (S,)

    def clear(self, q) -> np.ndarray:
        """``(...)`` bool, True where the arm at joints ``q (..., 6)`` rad has no point within the margin."""
        q = np.asarray(q, np.float64)
        if q.shape[-1:] != (6,):
            raise ValueError(f"q: expected joints (..., 6) in rad, got shape {q.shape}")
        if self.tree is None:
            return np.ones(q.shape[:-1], bool)
        return self.clear_at(ur5.joint_origins(q.reshape(-1, 6))).reshape(q.shape[:-1])

    def clear_at(self, origins) -> np.ndarray:
        """``(C,)`` bool, as ``clear`` for the arm whose DH origins are ``origins (C, 7, 3)`` (``ur5.
        joint_origins``, base frame, m): for callers that have them already."""
        origins = np.asarray(origins, np.float64)
        if origins.ndim != 3 or origins.shape[1:] != (7, 3):
            raise ValueError(f"origins: expected (C, 7, 3) joint origins in metres, got shape {origins.shape}")
        if self.tree is None:
            return np.ones(len(origins), bool)
        start, end = origins[:, _LINK], origins[:, _LINK + 1]
        centres = start + _WHERE[:, None] * (end - start)  # (C, S, 3)
        distance, _ = self.tree.query(centres.reshape(-1, 3), distance_upper_bound=float(self.query_radius.max()),
                                      workers=-1)
        return ~(distance.reshape(centres.shape[:2]) <= self.query_radius).any(axis=1)
