"""Moves of the UR5's flange as joint waypoints: straight lines (a robot's linear move), and joint-space moves.

Joint-space interpolation between two far-apart IK solutions swings the hand through space the planner never
checked (a 0.2 m wide 2F-140 in a printer's opening); a linear move keeps the flange on the segment between
the two poses and turns it about one axis (slerp), the joints solved at close steps, each solution the one
nearest the step before (so no wrist flips).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from . import ur5

STEP = 0.03  # m between waypoints
TURN = 0.2  # rad between waypoints
MAX_JOINT_STEP = 0.5  # rad: a larger joint move between two close waypoints is a wrist flip (a singularity)


def level_out(approach) -> np.ndarray:
    """``(..., 3)`` unit, level vectors against the horizontal part of ``approach (..., 3)`` (any frame with z
    up): the way back out of a machine the hand entered along it (zero where the approach is vertical)."""
    out = -np.asarray(approach, np.float64) * [1.0, 1.0, 0.0]
    return out / np.maximum(np.linalg.norm(out, axis=-1, keepdims=True), 1e-9)


def linear_waypoints(q_start, T_goal, joint_limits=ur5.JOINT_LIMITS) -> np.ndarray | None:
    """Joints ``(K, 6)`` (rad; K >= 2, the first ``q_start``) along the straight line from the flange pose at
    ``q_start (6,)`` to ``T_goal (4, 4)`` (T_base_flange, metres), at most ``STEP`` m and ``TURN`` rad
    apart; None when a waypoint is out of reach or the line crosses a singularity (a joint would jump)."""
    q_start, joint_limits = np.asarray(q_start, np.float64), np.asarray(joint_limits, np.float64)
    T0, T1 = np.asarray(ur5.fk(q_start), np.float64), np.asarray(T_goal, np.float64)
    if T1.shape != (4, 4):
        raise ValueError(f"T_goal: expected a (4, 4) pose, got shape {T1.shape}")
    rotations = Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]]))
    angle = (rotations[0].inv() * rotations[1]).magnitude()
    n = max(1, int(np.ceil(max(np.linalg.norm(T1[:3, 3] - T0[:3, 3]) / STEP, angle / TURN))))
    s = np.linspace(0.0, 1.0, n + 1)[1:]
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Slerp([0.0, 1.0], rotations)(s).as_matrix()
    T[:, :3, 3] = (1 - s)[:, None] * T0[:3, 3] + s[:, None] * T1[:3, 3]
    q_all, ok = (np.asarray(a) for a in ur5.ik(T, q_near=q_start, joint_limits=joint_limits))
    # each waypoint the solution nearest the one before (ur5.closest's rule, in NumPy: a device call per
    # waypoint would cost more than the arithmetic)
    waypoints = [q_start]
    for q_k, ok_k in zip(q_all, ok, strict=True):
        if not ok_k.any():
            return None
        q = q_k[np.argmin(np.where(ok_k, np.abs(q_k - waypoints[-1]).max(axis=-1), np.inf))]
        q = waypoints[-1] + (np.asarray(q, np.float64) - waypoints[-1] + np.pi) % (2 * np.pi) - np.pi  # no 2 pi jump
        if np.any(q < joint_limits[:, 0]) or np.any(q > joint_limits[:, 1]):
            return None
        if np.abs(q - waypoints[-1]).max() > MAX_JOINT_STEP:
            return None
        waypoints.append(q)
    return np.stack(waypoints)


def joint_waypoints(q_start, T_goal, joint_limits=ur5.JOINT_LIMITS) -> np.ndarray | None:
    """Joints ``(K, 6)`` from ``q_start (6,)`` to the IK solution for ``T_goal (4, 4)`` nearest it, linear in
    joint space at most ``TURN`` rad apart (for a move in free space, where a straight line would cross a
    singularity; check the hand at the waypoints); None when ``T_goal`` is out of reach."""
    q_start = np.asarray(q_start, np.float64)
    q_all, ok = ur5.ik(np.asarray(T_goal, np.float64), q_near=q_start, joint_limits=joint_limits)
    q_goal, found, _ = ur5.closest(q_all, ok, q_start)
    if not bool(found):
        return None
    q_goal = np.asarray(q_goal, np.float64)
    n = max(1, int(np.ceil(np.abs(q_goal - q_start).max() / TURN)))
    return q_start + np.linspace(0.0, 1.0, n + 1)[:, None] * (q_goal - q_start)
