"""Depth image -> camera-frame points (paper stages 4, 5 and 7), and a fixed-size random subset; jit-compiled.

Pinhole model as in Open3D's ``create_from_depth_image``: pixel (u, v) (column, row) with depth z (metres)
is p = ((u - cx) z / fx, (v - cy) z / fy, z) in the camera's optical frame (+z forward, +x right, +y down).
Outputs keep one slot per pixel (row-major, H*W) and a ``valid`` mask: nothing is compacted under jit.
The valid points equal Open3D's, in its order, to float32 rounding (tests: 1e-5 m).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp


@jax.jit
def backproject(depth, K, mask=None, min_depth: float = 0.0, max_depth: float = jnp.inf):
    """Points of every pixel.

    depth: ``(H, W)`` metres (0, NaN or inf = no measurement)
    K:     ``(3, 3)`` intrinsics [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], pixels
    mask:  ``(H, W)`` bool, pixels to keep (default: all)
    min_depth, max_depth: valid depth range, metres (exclusive of 0)

    Returns ``points (H*W, 3)`` metres in the camera frame and ``valid (H*W,)`` bool.
    """
    depth = jnp.asarray(depth, jnp.float32)
    H, W = depth.shape
    v, u = jnp.meshgrid(jnp.arange(H, dtype=jnp.float32), jnp.arange(W, dtype=jnp.float32), indexing="ij")
    z = jnp.where(jnp.isfinite(depth), depth, 0.0)
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    valid = (z > 0) & (z > min_depth) & (z < max_depth)
    if mask is not None:
        valid = valid & jnp.asarray(mask, bool)
    return jnp.stack([x, y, z], axis=-1).reshape(-1, 3), valid.reshape(-1)


@functools.partial(jax.jit, static_argnames=("size",))
def random_subset(key, points, valid, size: int, prefer=None):
    """A uniform random subset of ``size`` valid points, without replacement (all of them when fewer);
    valid points where ``prefer (N,)`` is True are taken first (then uniformly among the rest).

    points: ``(N, 3)``; valid: ``(N,)`` bool. Returns ``points (size, 3)``, ``valid (size,)`` and the chosen
    indices ``(size,)`` into the input; slots past the number of valid points are marked invalid.
    """
    priority = jax.random.uniform(key, valid.shape)
    if prefer is not None:
        priority = priority + jnp.asarray(prefer, priority.dtype)
    priority = jnp.where(valid, priority, -1.0)
    top, index = jax.lax.top_k(priority, size)
    return points[index], top >= 0.0, index
