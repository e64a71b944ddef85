"""The support plane under the target: given (``collision.plane``), or estimated from the scene cloud.

The estimate is a RANSAC plane (``kernels.plane_fit``) of the scene points near the target (its own points
left out), among the planes the target rests on: the camera on the free side, almost none of the target's
points below the plane, its lowest points at most ``support.max_gap`` above it. A tilted camera, a plane
partly hidden by objects and a small table on a large floor are all fine; a scene with no such plane
(``support.min_share`` of the nearby points, at least ``support.min_inliers``) has none, and says why.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from ..config import SupportConfig
from ..kernels.plane_fit import ransac_plane

BELOW_SHARE = 0.05  # a plane with more of the target's points below it (beyond the tolerance) is not its support
OWN_POINTS = 0.01  # m: scene points this close to the target's points are the target's


@dataclasses.dataclass(frozen=True)
class SupportPlane:
    """plane: ``(4,)`` (n, d) in the camera frame, free space n . p + d > 0 (the camera's side), |n| = 1, or
    None when there is none; source: "given", "estimated" or "none"; inlier_share and inliers: of the scene
    points near the target, for an estimate (else None); reason: why there is no plane, or "" when there is."""

    plane: np.ndarray | None
    source: str
    inlier_share: float | None = None
    inliers: int | None = None
    reason: str = ""

    def to_dict(self) -> dict:
        return {"plane": None if self.plane is None else [round(float(v), 6) for v in self.plane],
                "source": self.source, "inlier_share": self.inlier_share, "inliers": self.inliers,
                "reason": self.reason}


def check_plane_faces_camera(plane: np.ndarray, what: str = "collision.plane") -> np.ndarray:
    """``plane (4,)`` (camera frame) unchanged, or ValueError when the camera lies on or below it."""
    if not plane[3] > 0:
        raise ValueError(f"{what}: the camera lies {'on' if plane[3] == 0 else 'below'} the plane "
                         f"(n . p + d = {plane[3]:.4f} m at the camera): its normal must point to the camera's side, "
                         "the free space; negate all four numbers")
    return plane


def estimate_support(scene_points: np.ndarray, object_points: np.ndarray, config: SupportConfig,
                     seed: int = 0) -> SupportPlane:
    """The plane the target rests on (see the module docstring). scene_points ``(K, 3)`` (the downsampled
    scene) and object_points ``(N, 3)`` (the cleaned target), camera frame, metres."""
    c = config
    scene_points, object_points = np.asarray(scene_points, np.float64), np.asarray(object_points, np.float64)
    if len(object_points) == 0:
        return SupportPlane(None, "none", reason="the target has no points")
    centre = object_points.mean(axis=0)
    near = scene_points[np.linalg.norm(scene_points - centre, axis=1) < c.radius]
    if len(near):
        near = near[cKDTree(object_points).query(near, distance_upper_bound=OWN_POINTS)[0] > OWN_POINTS]
    if len(near) < c.min_inliers:
        return SupportPlane(None, "none", reason=f"{len(near)} scene points within {c.radius} m of the target "
                                                 f"besides its own (support.min_inliers: {c.min_inliers})")

    def rests_on(normals, offsets):  # (H,) bool: the target stands on each hypothesis
        heights = object_points @ normals.T + offsets  # (N, H)
        below = (heights < -2 * c.tolerance).mean(axis=0)
        return (below <= BELOW_SHARE) & (np.percentile(heights, 2, axis=0) <= c.max_gap)

    normal, offset, inliers = ransac_plane(near, np.random.default_rng(seed), c.tolerance, c.iterations,
                                           admissible=rests_on)
    share = inliers / len(near)
    if inliers < c.min_inliers or share < c.min_share:
        return SupportPlane(None, "none", share, inliers,
                            f"the best plane the target rests on holds {inliers} of the {len(near)} scene points "
                            f"near it ({100 * share:.0f} %; support.min_share {100 * c.min_share:.0f} %, "
                            f"min_inliers {c.min_inliers})")
    return SupportPlane(np.append(normal, offset), "estimated", round(share, 4), inliers)
