"""Quintic joint-space segments between rest states (paper stage 13), in float64 NumPy.

    q(t) = sum_k c_k t^k, k = 0..5, for t in [0, T]; position, velocity and acceleration are met exactly at
    both ends. Between rest states this is q0 + dq (10 s^3 - 15 s^4 + 6 s^5), s = t / T, whose peak velocity
    is 15 dq / (8 T) and peak acceleration 5.774 dq / T^2 (FACTS.md section 6).

Shapes: J joints, K waypoints, S samples. Units: rad, rad/s, rad/s^2, s.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

PEAK_ACCELERATION = 10.0 / np.sqrt(3.0)  # max |d2/ds2 (10 s^3 - 15 s^4 + 6 s^5)| = 5.7735


class Trajectory(NamedTuple):
    """Joint trajectory sampled at a fixed rate.

    t:            (S,) time from the start, s (the last sample is the end of the last segment)
    q, qd, qdd:   (S, J) positions (rad), velocities (rad/s), accelerations (rad/s^2)
    waypoints:    (K, J) the rest states the segments join, rad
    segment_ends: (K - 1,) end time of each segment, s
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    waypoints: np.ndarray
    segment_ends: np.ndarray


def quintic_coefficients(q0, v0, a0, q1, v1, a1, duration) -> np.ndarray:
    """``(6, J)`` coefficients c_0..c_5 of the quintic meeting (q, v, a) = (q0, v0, a0) at t = 0 and
    (q1, v1, a1) at t = duration; inputs ``(J,)`` (or scalars), duration > 0 s."""
    q0, v0, a0, q1, v1, a1 = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (q0, v0, a0, q1, v1, a1)))
    T = float(duration)
    if not T > 0:
        raise ValueError(f"duration: expected > 0 s, got {duration}")
    h = q1 - q0
    c3 = (20 * h - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T**2) / (2 * T**3)
    c4 = (-30 * h + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4)
    c5 = (12 * h - 6 * (v1 + v0) * T + (a1 - a0) * T**2) / (2 * T**5)
    return np.stack([q0, v0, a0 / 2, c3, c4, c5])


def evaluate(coefficients: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration ``(S, J)`` of ``coefficients (6, J)`` at times ``t (S,)``."""
    t = np.asarray(t, dtype=np.float64)[:, None]
    c = coefficients
    q = sum(c[k] * t**k for k in range(6))
    qd = sum(k * c[k] * t ** (k - 1) for k in range(1, 6))
    qdd = sum(k * (k - 1) * c[k] * t ** (k - 2) for k in range(2, 6))
    return q, qd, qdd


def rest_to_rest_duration(dq, v_max, a_max, min_duration: float = 0.1) -> float:
    """Shortest T for which the rest-to-rest quintic over ``dq (J,)`` keeps every joint within ``v_max`` and
    ``a_max`` (``(J,)`` or scalars): max over joints of 15 |dq| / (8 v_max) and sqrt(5.774 |dq| / a_max)."""
    dq = np.abs(np.asarray(dq, dtype=np.float64))
    by_velocity = 15.0 * dq / (8.0 * np.asarray(v_max, dtype=np.float64))
    by_acceleration = np.sqrt(PEAK_ACCELERATION * dq / np.asarray(a_max, dtype=np.float64))
    return float(max(min_duration, by_velocity.max(), by_acceleration.max()))


def trajectory(waypoints, v_max, a_max, rate_hz: float = 125.0) -> Trajectory:
    """Rest-to-rest quintic segments through ``waypoints (K, J)`` (rad), each as short as the limits
    allow, sampled at ``rate_hz`` (the UR CB3 controller streams at 125 Hz)."""
    W = np.asarray(waypoints, dtype=np.float64)
    if W.ndim != 2 or len(W) < 2 or not np.all(np.isfinite(W)):
        raise ValueError(f"waypoints: expected a finite (K >= 2, J) array, got shape {W.shape}")
    if not rate_hz > 0:
        raise ValueError(f"rate_hz: expected > 0, got {rate_hz}")
    zeros = np.zeros(W.shape[1])
    durations = [rest_to_rest_duration(b - a, v_max, a_max) for a, b in zip(W[:-1], W[1:], strict=True)]
    ends = np.cumsum(durations)
    t = np.append(np.arange(0.0, ends[-1], 1.0 / rate_hz), ends[-1])
    segment = np.minimum(np.searchsorted(ends, t, side="right"), len(durations) - 1)
    starts = ends - durations
    q, qd, qdd = (np.empty((len(t), W.shape[1])) for _ in range(3))
    for k, duration in enumerate(durations):
        sel = segment == k
        coefficients = quintic_coefficients(W[k], zeros, zeros, W[k + 1], zeros, zeros, duration)
        q[sel], qd[sel], qdd[sel] = evaluate(coefficients, t[sel] - starts[k])
    return Trajectory(t, q, qd, qdd, W, ends)
