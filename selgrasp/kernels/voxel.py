"""Voxel-grid downsampling (paper stage 8), as Open3D's ``voxel_down_sample``; jit-compiled.

Voxels are cells of side ``voxel_size`` anchored at (min over valid points) - voxel_size / 2, as in Open3D;
each occupied voxel gives the mean of its points. The output has the input's length: the first ``count``
slots hold the voxel means in increasing (ix, iy, iz) order, the rest are marked invalid. The voxel set
equals Open3D's and the means agree to float32 rounding (tests: 1e-6 m).

Each voxel is one int32 key (ix * 1024 + iy) * 1024 + iz: sorting plain keys and finding each point's voxel
by binary search is about 3x faster on the CPU than sorting (key, index) pairs. So the valid points may span
at most ``MAX_CELLS`` voxels per axis; ``overflow`` reports a cloud that does not (crop it by depth, or use
larger voxels); the public wrappers raise on it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

MAX_CELLS = 1024  # voxels per axis
_NO_VOXEL = jnp.iinfo(jnp.int32).max


@jax.jit
def voxel_downsample(points, valid, voxel_size: float):
    """points ``(N, 3)`` metres, valid ``(N,)`` bool, voxel_size metres > 0.

    Returns ``centroids (N, 3)`` metres, ``valid (N,)`` bool, ``count ()`` int32 (occupied voxels) and
    ``overflow ()`` bool (the valid points span more than MAX_CELLS voxels on some axis: result unusable).
    """
    n = points.shape[0]
    low = jnp.min(jnp.where(valid[:, None], points, jnp.inf), axis=0) - 0.5 * voxel_size
    cell = jnp.floor((points - low) / voxel_size).astype(jnp.int32)
    overflow = jnp.any(valid[:, None] & (cell >= MAX_CELLS))
    key = (cell[:, 0] * MAX_CELLS + cell[:, 1]) * MAX_CELLS + cell[:, 2]
    key = jnp.where(valid, key, _NO_VOXEL)
    ordered = jnp.sort(key)
    first = jnp.concatenate([jnp.ones(1, bool), ordered[1:] != ordered[:-1]]) & (ordered != _NO_VOXEL)
    slot = jnp.where(first, jnp.cumsum(first) - 1, n)
    voxel_keys = jnp.full(n, _NO_VOXEL).at[slot].set(ordered, mode="drop")  # sorted, padded with _NO_VOXEL
    voxel = jnp.searchsorted(voxel_keys, key, method="scan")
    weight = valid.astype(points.dtype)
    sums = jax.ops.segment_sum(points * weight[:, None], voxel, num_segments=n)
    counts = jax.ops.segment_sum(weight, voxel, num_segments=n)
    occupied = counts > 0
    centroids = jnp.where(occupied[:, None], sums / jnp.maximum(counts, 1.0)[:, None], 0.0)
    return centroids, occupied, jnp.sum(occupied).astype(jnp.int32), overflow
