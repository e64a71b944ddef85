"""Score and orientation filters (paper stage 10); jit-compiled, they AND into a valid mask (no compaction).

Angles between a grasp rotation R and the current gripper rotation R_a (both in one frame):
- approach angle: between the approach axes, acos(z . z_a);
- rotation angle: the geodesic angle of R_a^T R, the smaller of those of R and of R turned by pi about its
  approach axis (a parallel-jaw grasp and its 180-degree twin, fingers swapped, are the same grasp).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


@jax.jit
def orientation_angles(poses, R_current):
    """``(approach_angle (G,), rotation_angle (G,))`` in radians for ``poses (G, 4, 4)`` against
    ``R_current (3, 3)``, both in the same frame."""
    R = poses[:, :3, :3]
    M = jnp.einsum("ji,gjk->gik", R_current, R, precision="highest")  # R_a^T R
    approach = jnp.arccos(jnp.clip(M[:, 2, 2], -1.0, 1.0))
    trace = M[:, 0, 0] + M[:, 1, 1] + M[:, 2, 2]
    trace_twin = -M[:, 0, 0] - M[:, 1, 1] + M[:, 2, 2]  # R Rz(pi): x and y flip sign
    best = jnp.maximum(trace, trace_twin)
    rotation = jnp.arccos(jnp.clip(0.5 * (best - 1.0), -1.0, 1.0))
    return approach, rotation


@jax.jit
def stage10_mask(valid, scores, poses, R_current, min_score, max_approach_angle, max_rotation_angle):
    """``valid & (scores > min_score) & (approach angle <= max_approach_angle) & (rotation angle <=
    max_rotation_angle)`` for G grasps (angles in radians; pass pi to switch an angle test off).

    Returns ``(keep (G,), score_ok (G,), orientation_ok (G,), approach_angle (G,), rotation_angle (G,))``.
    """
    approach, rotation = orientation_angles(poses, R_current)
    score_ok = valid & (scores > min_score)
    orientation_ok = (approach <= max_approach_angle) & (rotation <= max_rotation_angle)
    return score_ok & orientation_ok, score_ok, orientation_ok, approach, rotation
