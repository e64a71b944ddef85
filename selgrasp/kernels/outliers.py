"""Statistical outlier removal (paper stage 6), as Open3D's ``remove_statistical_outlier``; jit-compiled.

For every valid point, the mean distance to its ``nb_neighbors`` nearest valid points (itself included, as
Open3D counts it); a point is an inlier when that mean is below mean + std_ratio * std (sample standard
deviation) of the means over all valid points. The inlier set equals Open3D's exactly in the tests.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from .neighbors import knn


@functools.partial(jax.jit, static_argnames=("nb_neighbors",))
def statistical_inliers(points, valid, nb_neighbors: int = 20, std_ratio: float = 2.0):
    """``(N,)`` bool: valid points that pass the test. points ``(N, 3)`` metres, valid ``(N,)`` bool."""
    distance, _ = knn(points, valid, nb_neighbors)
    mean = jnp.mean(distance, axis=-1)  # inf where fewer than nb_neighbors valid points
    ok = valid & jnp.isfinite(mean)
    count = jnp.sum(ok)
    cloud_mean = jnp.sum(jnp.where(ok, mean, 0.0)) / jnp.maximum(count, 1)
    variance = jnp.sum(jnp.where(ok, (mean - cloud_mean) ** 2, 0.0)) / jnp.maximum(count - 1, 1)
    return ok & (mean < cloud_mean + std_ratio * jnp.sqrt(variance))
