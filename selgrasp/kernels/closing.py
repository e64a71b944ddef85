"""Where a parallel gripper's pads, closing, stop on a cloud (the fingers of a 2F-140 go deeper as they close,
so how far they close decides how low they reach); jit-compiled."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .sdf_grid import finger_offset


@jax.jit
def closed_opening(poses, widths, points, valid, sdf, pad_box):
    """``(G,)`` metres: the opening at which the pads, closing from ``widths (G,)`` at ``poses (G, 4, 4)``
    (T_frame_grasp), stop on the ``valid (N,)`` rows of ``points (N, 3)`` (same frame, m): the points'
    extent along x among those in the box the pads sweep, at most ``widths``; 0 where none is there.

    sdf:     the gripper's ``GripperSDF`` (its finger offset table)
    pad_box: ``(2, 3)`` the pad's bounds in the +x finger's frame (inner face on x = 0), m
    """
    offsets = finger_offset(jnp, sdf, widths, poses.dtype)

    def one(args):
        T, offset = args
        local = jnp.matmul(points - T[:3, 3], T[:3, :3], precision="highest")  # (N, 3) in the grasp frame
        low, high = offset[1:] + pad_box[0, 1:], offset[1:] + pad_box[1, 1:]
        inside = (valid & (jnp.abs(local[:, 0]) < offset[0]) & jnp.all(local[:, 1:] > low, axis=1)
                  & jnp.all(local[:, 1:] < high, axis=1))
        extent = jnp.max(jnp.where(inside, local[:, 0], -jnp.inf)) - jnp.min(jnp.where(inside, local[:, 0], jnp.inf))
        return jnp.where(jnp.any(inside), extent, 0.0)

    return jnp.minimum(jax.lax.map(one, (poses, offsets), batch_size=256), widths)
