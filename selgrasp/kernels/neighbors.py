"""k nearest neighbours by blocked brute force (for clouds of a few thousand points); jit-compiled.

Distances come from |q|^2 + |p|^2 - 2 q.p on points centred on their mean (so the cancellation costs
nothing at 0.5 m from the camera), with full-precision products (GPUs default to TF32 for float32).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

BLOCK = 256  # query rows per step: a (BLOCK, N) distance tile at a time


@functools.partial(jax.jit, static_argnames=("k",))
def knn(points, valid, k: int):
    """The ``k`` nearest valid points of every point, the point itself included (distance 0 first).

    points: ``(N, 3)`` metres; valid: ``(N,)`` bool. Returns ``distance (N, k)`` metres (ascending; inf
    where fewer than k valid points exist) and ``index (N, k)`` int32.
    """
    n = points.shape[0]
    points = points - jnp.sum(jnp.where(valid[:, None], points, 0.0), axis=0) / jnp.maximum(jnp.sum(valid), 1)
    pad = (-n) % BLOCK
    queries = jnp.pad(points, ((0, pad), (0, 0))).reshape(-1, BLOCK, 3)
    squared_norms = jnp.sum(points * points, axis=-1)

    def block(q):
        dot = jnp.matmul(q, points.T, precision="highest")
        d2 = jnp.sum(q * q, axis=-1)[:, None] + squared_norms[None, :] - 2.0 * dot
        d2 = jnp.where(valid[None, :], jnp.maximum(d2, 0.0), jnp.inf)
        neg, index = jax.lax.top_k(-d2, k)
        return jnp.sqrt(-neg), index

    distance, index = jax.lax.map(block, queries)
    return distance.reshape(-1, k)[:n], index.reshape(-1, k)[:n]
