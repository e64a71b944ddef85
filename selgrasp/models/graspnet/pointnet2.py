"""PointNet++ set abstraction in JAX: farthest-point sampling, ball query, shared MLP and max pooling.

Shapes: N input points, S sampled centres, K neighbours per centre, C feature channels. Everything is for
one cloud; ``jax.vmap`` batches it. Coordinates in metres.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp


def farthest_point_sample(points: jax.Array, count: int) -> jax.Array:
    """``(count,)`` indices into ``points (N, 3)``: the first point, then repeatedly the one farthest from
    those chosen (deterministic; shuffle the cloud for a random start)."""
    def step(k, state):
        chosen, nearest = state
        d = jnp.sum((points - points[chosen[k - 1]]) ** 2, axis=-1)
        nearest = jnp.minimum(nearest, d)
        return chosen.at[k].set(jnp.argmax(nearest)), nearest

    chosen = jnp.zeros(count, jnp.int32)
    nearest = jnp.full(points.shape[0], jnp.inf, points.dtype)
    chosen, _ = jax.lax.fori_loop(1, count, step, (chosen, nearest))
    return chosen


def ball_query(points: jax.Array, centres: jax.Array, radius: float, count: int) -> jax.Array:
    """``(S, count)`` indices into ``points (N, 3)``: for each of ``centres (S, 3)`` its ``count`` nearest
    points, those farther than ``radius`` replaced by the nearest one (PointNet++'s padding)."""
    d2 = jnp.sum((centres[:, None, :] - points[None, :, :]) ** 2, axis=-1)  # (S, N)
    neg, index = jax.lax.top_k(-d2, count)
    return jnp.where(-neg <= radius * radius, index, index[:, :1])


class SharedMLP(eqx.Module):
    """Pointwise MLP with ReLU after every layer: ``(..., C_in) -> (..., C_out)``."""

    layers: tuple

    def __init__(self, sizes, key):
        keys = jax.random.split(key, len(sizes) - 1)
        self.layers = tuple(eqx.nn.Linear(a, b, key=k) for a, b, k in zip(sizes[:-1], sizes[1:], keys, strict=True))

    def __call__(self, x):
        for layer in self.layers:
            x = jax.nn.relu(x @ layer.weight.T + layer.bias)
        return x


class SetAbstraction(eqx.Module):
    """One PointNet++ level: ``centres`` FPS centres, ``neighbours`` within ``radius`` grouped with their
    coordinates relative to the centre (divided by ``radius``) and their features, a shared MLP, max pooling.
    ``(points (N, 3), features (N, C) or None) -> (centres (S, 3), features (S, C_out))``."""

    mlp: SharedMLP
    centres: int = eqx.field(static=True)
    neighbours: int = eqx.field(static=True)
    radius: float = eqx.field(static=True)

    def __init__(self, centres: int, neighbours: int, radius: float, in_features: int, sizes, key):
        self.centres, self.neighbours, self.radius = centres, neighbours, radius
        self.mlp = SharedMLP((3 + in_features, *sizes), key)

    def __call__(self, points, features=None):
        centres = points[farthest_point_sample(jax.lax.stop_gradient(points), self.centres)]
        group = ball_query(points, centres, self.radius, self.neighbours)  # (S, K)
        local = (points[group] - centres[:, None, :]) / self.radius
        if features is not None:
            local = jnp.concatenate([local, features[group]], axis=-1)
        return centres, jnp.max(self.mlp(local), axis=1)


class GlobalAbstraction(eqx.Module):
    """The last level: every point (coordinates and features) through a shared MLP, max pooled to one
    ``(C_out,)`` vector."""

    mlp: SharedMLP

    def __init__(self, in_features: int, sizes, key):
        self.mlp = SharedMLP((3 + in_features, *sizes), key)

    def __call__(self, points, features):
        return jnp.max(self.mlp(jnp.concatenate([points, features], axis=-1)), axis=0)
