"""Quintic segments: exact boundary conditions, derivatives, limits, 125 Hz sampling."""

import numpy as np
import pytest

from selgrasp.kernels import quintic


def test_general_boundary_conditions_are_met_exactly():
    rng = np.random.default_rng(0)
    q0, v0, a0, q1, v1, a1 = rng.normal(size=(6, 6))
    c = quintic.quintic_coefficients(q0, v0, a0, q1, v1, a1, 1.7)
    q, qd, qdd = quintic.evaluate(c, np.array([0.0, 1.7]))
    np.testing.assert_allclose(q, [q0, q1], atol=1e-12)
    np.testing.assert_allclose(qd, [v0, v1], atol=1e-12)
    np.testing.assert_allclose(qdd, [a0, a1], atol=1e-11)


def test_derivatives_match_finite_differences():
    rng = np.random.default_rng(1)
    c = quintic.quintic_coefficients(*rng.normal(size=(6, 3)), 2.0)
    t = np.linspace(0.1, 1.9, 7)
    h = 1e-6
    q_plus, qd_plus, _ = quintic.evaluate(c, t + h)
    q_minus, qd_minus, _ = quintic.evaluate(c, t - h)
    _, qd, qdd = quintic.evaluate(c, t)
    np.testing.assert_allclose((q_plus - q_minus) / (2 * h), qd, atol=1e-6)
    np.testing.assert_allclose((qd_plus - qd_minus) / (2 * h), qdd, atol=1e-5)


def test_plan_respects_limits_and_samples_at_the_rate():
    waypoints = np.array([[0, 0, 0, 0, 0, 0], [1.2, -0.4, 0.3, 0, 2.0, -1], [1.3, -0.4, 0.3, 0, 2.0, -1.0]])
    v_max, a_max = np.pi, 2.0
    tr = quintic.trajectory(waypoints, v_max, a_max, rate_hz=125.0)
    assert np.abs(tr.qd).max() <= v_max * (1 + 1e-9) and np.abs(tr.qdd).max() <= a_max * (1 + 1e-9)
    assert np.isclose(np.abs(tr.qdd).max(), a_max, rtol=0.02) or np.isclose(np.abs(tr.qd).max(), v_max, rtol=0.02)
    assert np.all(np.diff(tr.t) <= 1 / 125 + 1e-12) and np.all(np.diff(tr.t) > 0)
    np.testing.assert_allclose(tr.q[0], waypoints[0], atol=1e-12)
    np.testing.assert_allclose(tr.q[-1], waypoints[-1], atol=1e-12)
    np.testing.assert_allclose(tr.qd[[0, -1]], 0.0, atol=1e-12)
    for end, waypoint in zip(tr.segment_ends, waypoints[1:], strict=True):  # at rest on every waypoint
        k = np.argmin(np.abs(tr.t - end))
        assert abs(tr.t[k] - end) < 1 / 125
        np.testing.assert_allclose(tr.q[k], waypoint, atol=1e-4)  # zero velocity and acceleration there
    assert np.isclose(tr.t[-1], tr.segment_ends[-1])


def test_bad_inputs():
    with pytest.raises(ValueError, match="waypoints"):
        quintic.trajectory(np.zeros((1, 6)), 1.0, 1.0)
    with pytest.raises(ValueError, match="duration"):
        quintic.quintic_coefficients(0, 0, 0, 1, 0, 0, 0.0)
