"""The UR5's links against obstacle points: conservative (no point within the margin of a link is missed),
not far off (points clearly outside are not hits), batched, and its bad inputs."""

import numpy as np
import pytest

from selgrasp.robot import ur5
from selgrasp.robot.arm_clearance import ArmClearance

Q = np.array([0.3, -1.2, 1.6, -1.9, -1.5, 0.4])


def _capsule_distance(points, q):
    """Exact distance of each point to the surface of the nearest link from the shoulder on (negative inside)."""
    origins = np.asarray(ur5.joint_origins(q), np.float64)
    best = np.full(len(points), np.inf)
    for k in range(1, 6):
        a, b = origins[k], origins[k + 1]
        t = np.clip((points - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        d = np.linalg.norm(points - (a + t[:, None] * (b - a)), axis=1) - ur5.LINK_RADII[k]
        best = np.minimum(best, d)
    return best


def test_every_point_within_the_margin_is_found_and_far_points_are_not():
    rng = np.random.default_rng(0)
    origins = np.asarray(ur5.joint_origins(Q), np.float64)
    points = origins[rng.integers(1, 7, 4000)] + rng.normal(0.0, 0.08, (4000, 3))
    distance = _capsule_distance(points, Q)
    margin = 0.01
    clear = np.array([ArmClearance(p[None], margin).clear(Q) for p in points])
    assert not clear[distance < margin].any()  # conservative: nothing within the margin passes
    assert clear[distance > margin + 0.02].all()  # and the spheres' slack is under 2 cm
    assert (distance < margin).sum() > 100 and (distance > margin + 0.02).sum() > 100


def test_batched_configurations_and_an_empty_scene():
    point = np.asarray(ur5.joint_origins(Q), np.float64)[3]  # on the elbow
    q = np.stack([Q, Q + [1.5, 0, 0, 0, 0, 0]])[None]  # (1, 2, 6): the second turns the arm away
    assert ArmClearance(point[None], 0.0).clear(q).tolist() == [[False, True]]
    assert ArmClearance(np.zeros((0, 3)), 0.01).clear(q).tolist() == [[True, True]]
    origins = np.asarray(ur5.joint_origins(q[0]), np.float64)  # what stage 13 has already
    assert ArmClearance(point[None], 0.0).clear_at(origins).tolist() == [False, True]


def test_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match="points"):
        ArmClearance(np.zeros((4, 2)), 0.01)
    with pytest.raises(ValueError, match="margin"):
        ArmClearance(np.zeros((4, 3)), -0.01)
    with pytest.raises(ValueError, match="q: expected"):
        ArmClearance(np.zeros((4, 3)), 0.01).clear(np.zeros(5))
    with pytest.raises(ValueError, match="origins: expected"):
        ArmClearance(np.zeros((4, 3)), 0.01).clear_at(np.zeros((2, 6, 3)))
