"""RANSAC plane fits of point clouds (NumPy, on the host: the clouds are compacted there and vary in size).

    normal, offset = ransac_plane(points, rng, tolerance=0.01)      # n . p + offset = 0, |n| = 1

The plane is refined by least squares (SVD) on its inliers and oriented so that the frame's origin (the
camera) lies on its positive side: ``n . p + offset > 0`` is the camera's side, ``offset > 0``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def ransac_plane(points: np.ndarray, rng: np.random.Generator, tolerance: float, iterations: int = 256,
                 sample_points: int = 4000, admissible: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                 ) -> tuple[np.ndarray, float, int]:
    """The plane of ``points (N, 3)`` (m) that most of them lie within ``tolerance`` m of.

    Hypotheses are planes through ``iterations`` random triples; each is scored by its inliers among
    ``sample_points`` random points, and hypotheses that ``admissible(normals (H, 3), offsets (H,)) -> (H,)
    bool`` rejects (planes oriented towards the origin, as returned) do not count. The best is refined by least
    squares on its inliers among all ``points``. Returns ``(normal (3,), offset, inliers)``, inliers counted
    among all points; ``inliers == 0`` (and a zero normal) when no admissible hypothesis exists.
    """
    points = np.asarray(points, np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points: expected (N, 3) metres, got shape {points.shape}")
    if not tolerance > 0:
        raise ValueError(f"tolerance: expected > 0 m, got {tolerance!r}")
    if len(points) < 3:
        return np.zeros(3), 0.0, 0
    sample = points[rng.choice(len(points), min(len(points), sample_points), replace=False)]
    triples = sample[rng.integers(0, len(sample), (iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    length = np.linalg.norm(normals, axis=1)
    keep = length > 1e-12
    normals, offsets = _towards_origin(normals[keep] / length[keep, None], triples[keep, 0])
    support = (np.abs(sample @ normals.T + offsets) < tolerance).sum(axis=0)
    if admissible is not None and len(normals):
        support = np.where(admissible(normals, offsets), support, 0)
    if not len(support) or support.max() < 3:
        return np.zeros(3), 0.0, 0
    best = int(np.argmax(support))
    normal, offset = normals[best], offsets[best]
    for _ in range(2):  # least squares on the inliers, twice (the first fit's inliers are a hypothesis's)
        inliers = points[np.abs(points @ normal + offset) < tolerance]
        centre = inliers.mean(axis=0)
        fitted = np.linalg.svd(inliers - centre, full_matrices=False)[2][-1]
        normal, offset = (v[0] for v in _towards_origin(fitted[None], centre[None]))
    return normal, float(offset), int(np.count_nonzero(np.abs(points @ normal + offset) < tolerance))


def _towards_origin(normals: np.ndarray, on_plane: np.ndarray):
    """Unit normals ``(H, 3)`` through the points ``on_plane (H, 3)`` flipped so the origin is on their positive
    side; returns ``(normals, offsets (H,))`` with ``n . p + offset = 0`` on the plane."""
    offsets = -np.einsum("ij,ij->i", normals, on_plane)
    sign = np.where(offsets < 0, -1.0, 1.0)
    return normals * sign[:, None], offsets * sign
