"""Stage 13's moves: straight lines of the flange, joint-space moves, and the trajectory through them."""

import numpy as np
import pytest

from selgrasp.robot import paths, ur5

Q0 = np.array([0.2, -1.3, 1.5, -1.8, -1.5, 0.3])


def _fk(q):
    return np.asarray(ur5.fk(q), np.float64)


def test_a_linear_move_keeps_the_flange_on_the_segment():
    T0 = _fk(Q0)
    T1 = T0.copy()
    T1[:3, 3] += [0.10, -0.05, 0.08]
    T1[:3, :3] = T1[:3, :3] @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 deg about z
    W = paths.linear_waypoints(Q0, T1)
    assert W is not None and len(W) >= 8  # 90 deg at <= 0.2 rad a step
    np.testing.assert_allclose(W[0], Q0)
    np.testing.assert_allclose(_fk(W[-1]), T1, atol=1e-4)
    positions = np.stack([_fk(q)[:3, 3] for q in W])
    direction = (T1[:3, 3] - T0[:3, 3]) / np.linalg.norm(T1[:3, 3] - T0[:3, 3])
    off_line = np.linalg.norm(np.cross(positions - T0[:3, 3], direction), axis=1)
    assert off_line.max() < 1e-4
    assert np.all(np.linalg.norm(np.diff(positions, axis=0), axis=1) <= paths.STEP + 1e-6)
    assert np.abs(np.diff(W, axis=0)).max() <= paths.MAX_JOINT_STEP
    assert (ur5.branch(W) == ur5.branch(Q0)).all()  # stage 12 solves the goals on the start's branch


def test_out_of_reach_and_joint_space_moves():
    far = _fk(Q0)
    far[:3, 3] = [1.5, 0.0, 0.3]  # beyond the UR5's 0.85 m reach
    assert paths.linear_waypoints(Q0, far) is None and paths.joint_waypoints(Q0, far) is None
    q1 = Q0 + [0.8, -0.3, 0.4, 0.6, -0.5, 1.2]
    W = paths.joint_waypoints(Q0, _fk(q1))
    np.testing.assert_allclose(_fk(W[-1]), _fk(q1), atol=1e-4)
    assert np.abs(np.diff(W, axis=0)).max() <= paths.TURN + 1e-9
    with pytest.raises(ValueError, match="T_goal"):
        paths.linear_waypoints(Q0, np.eye(3))


def test_level_out_reverses_the_approach_s_horizontal_part():
    approach = np.array([[np.cos(0.5), 0.0, -np.sin(0.5)], [0.0, 3.0, -1.0], [0.0, 0.0, -1.0]])
    expected = [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 0.0]]
    np.testing.assert_allclose(paths.level_out(approach), expected, atol=1e-12)
