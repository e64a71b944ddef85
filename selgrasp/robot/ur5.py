"""UR5 (CB3) kinematics: forward, closed-form inverse (Hawkins 2013), joint aliases; batched and jit-compiled.

Frames: ``base`` is the standard-DH base frame (z up along joint 1; the UR controller's "base" frame is this one
turned by pi about z), ``flange`` is the tool flange (DH frame 6: z out of the flange). Joints in radians.

    fk(q (..., 6))        -> T_base_flange (..., 4, 4)
    ik(T (..., 4, 4))     -> q (..., 8, 6), valid (..., 8)     8 = 2 shoulder x 2 wrist x 2 elbow branches
    closest(q, valid, q0) -> q (..., 6), found (...)           the solution (and 2 pi alias) nearest to q0
    branch(q (..., 6))    -> (...) int                         which of the 8 solutions q is

``ik`` returns each branch with its joints moved by multiples of 2 pi to the alias nearest ``q_near`` inside
the joint limits; a branch is valid when it exists (the wrist centre is outside the d4 cylinder, the elbow can
reach), every joint has an alias inside the limits and ``T`` is rigid; then ``fk(q) = T`` (tested). At the
wrist singularity (sin q5 = 0) q6 is free and set to ``q_near[5]``.

NumPy in, NumPy out: on NumPy input (or lists) each function pads its batch to the next power of two (at least
``FEWEST_ROWS``), so that a planner's ever-changing batch sizes compile a few kernels rather than one per size,
and returns NumPy arrays (batches of up to ``HOST_ROWS`` run on JAX's CPU device even beside a GPU: a planner's
many small calls).
JAX arrays in (device-resident or traced inside a caller's jit), JAX arrays out, unpadded.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..shapes import padded_size

# Standard DH (a [m], d [m], alpha [rad]) of the UR5 CB3; FACTS.md section 3.
DH_A = (0.0, -0.42500, -0.39225, 0.0, 0.0, 0.0)
DH_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
DH_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)
LINK_RADII = (0.06, 0.055, 0.045, 0.04, 0.04, 0.035)  # m (approx.), of the capsule from DH origin k to k + 1
JOINT_LIMITS = np.array([[-2 * np.pi, 2 * np.pi]] * 6)  # rad; the elbow is often restricted to +/- pi
ELBOW_TOLERANCE = 1e-5  # |cos q3| up to 1 + this counts as reachable (a stretched arm in float32)
RIGID_TOLERANCE = 1e-3  # max |R^T R - I| entry of a pose ik accepts
HOST_ROWS = 256  # NumPy batches up to this many rows run on the CPU: a GPU round trip costs more than the work
FEWEST_ROWS = 16  # NumPy batches are padded to at least this many rows: one kernel for all the smallest batches


# Rigid transforms inside this module are 3x4 nested lists of arrays (rows of [R | t]) with Python floats for
# constant entries: products of such "symbolic" matrices trace to one fused elementwise kernel per batch, which
# on the CPU is several times faster than batched 4x4 matrix products.


def _mul(x, y):
    if isinstance(x, float) and x in (0.0, 1.0):
        return y if x == 1.0 else 0.0
    if isinstance(y, float) and y in (0.0, 1.0):
        return x if y == 1.0 else 0.0
    return x * y


def _sum(*terms):
    terms = [t for t in terms if not (isinstance(t, float) and t == 0.0)]
    return sum(terms[1:], terms[0]) if terms else 0.0


def _compose(A, B):
    """A @ B for 3x4 affine rows."""
    rows = []
    for i in range(3):
        row = [_sum(*(_mul(A[i][k], B[k][j]) for k in range(3))) for j in range(3)]
        row.append(_sum(*(_mul(A[i][k], B[k][3]) for k in range(3)), A[i][3]))
        rows.append(row)
    return rows


def _invert(A):
    Rt = [[A[j][i] for j in range(3)] for i in range(3)]
    return [[*Rt[i], -_sum(*(_mul(Rt[i][k], A[k][3]) for k in range(3)))] for i in range(3)]


def _dh(theta, i, cos_sin=None):
    """Standard DH link ``i``: Rz(theta) Tz(d) Tx(a) Rx(alpha), as 3x4 affine rows (``cos_sin``: known
    (cos theta, sin theta), to skip recomputing them)."""
    c, s = (jnp.cos(theta), jnp.sin(theta)) if cos_sin is None else cos_sin
    ca, sa = float(np.round(np.cos(DH_ALPHA[i]), 12)), float(np.round(np.sin(DH_ALPHA[i]), 12))
    a, d = DH_A[i], DH_D[i]
    return [
        [c, _mul(-ca, s), _mul(sa, s), _mul(a, c)],
        [s, _mul(ca, c), _mul(-sa, c), _mul(a, s)],
        [0.0, sa, ca, d],
    ]


def _to_matrix(A, like):
    rows = [[jnp.broadcast_to(jnp.asarray(v, like.dtype), like.shape) for v in row] for row in A]
    rows.append([jnp.zeros_like(like)] * 3 + [jnp.ones_like(like)])
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def _batched(fn, batch: tuple, batched, *fixed):
    """``fn(*flat, *fixed)``, ``fn`` jitted over one leading batch axis, ``batched``: (array, core shape) pairs
    each broadcast to ``batch`` + core and flattened to (B, *core). Returns the outputs reshaped to ``batch`` +
    their core: JAX arrays when any input is one, else NumPy arrays, B padded to a power of two (the last
    entry repeated; at least ``FEWEST_ROWS``) and cut back; up to ``HOST_ROWS`` padded rows run on the host's
    CPU."""
    if any(isinstance(x, jax.Array) for x, _ in batched):
        flat = [jnp.broadcast_to(x, batch + core).reshape((-1,) + core) for x, core in batched]
        return tuple(y.reshape(batch + y.shape[1:]) for y in fn(*flat, *fixed))
    n = int(np.prod(batch, dtype=int))
    flat = [np.broadcast_to(np.asarray(x), batch + core).reshape((-1,) + core) for x, core in batched]
    rows = np.minimum(np.arange(padded_size(max(n, FEWEST_ROWS))), max(n - 1, 0))  # row n - 1 repeated (zeros if n = 0)
    flat = [f[rows] if n else np.zeros((len(rows),) + f.shape[1:], f.dtype) for f in flat]
    with jax.default_device(_host_cpu() if len(rows) <= HOST_ROWS else None):
        return tuple(np.asarray(y)[:n].reshape(batch + y.shape[1:]) for y in fn(*flat, *fixed))


@functools.cache
def _host_cpu():
    """JAX's CPU device (None when JAX runs without its CPU platform)."""
    try:
        return jax.devices("cpu")[0]
    except RuntimeError:
        return None


def _as_array(x):
    """A JAX array (or a tracer) as it is, anything else as a NumPy array (no trip to the device and back)."""
    return x if isinstance(x, jax.Array) else np.asarray(x)


def _batch(x, core_ndim: int, name: str, core: str) -> tuple:
    shape = jnp.shape(x)
    if len(shape) < core_ndim:
        raise ValueError(f"{name}: expected shape (..., {core}), got {shape}")
    return tuple(shape[:len(shape) - core_ndim])


@jax.jit
def _joint_origins(q):
    T, origins = None, [jnp.zeros(q.shape[:-1] + (3,), q.dtype)]
    for i in range(6):
        T = _dh(q[..., i], i) if T is None else _compose(T, _dh(q[..., i], i))
        origins.append(jnp.stack([jnp.broadcast_to(jnp.asarray(T[k][3], q.dtype), q.shape[:-1]) for k in range(3)],
                                 axis=-1))
    return (jnp.stack(origins, axis=-2),)


def joint_origins(q):
    """``(..., 7, 3)`` origins of DH frames 0..6 in the base frame (the base, each joint, the flange), metres,
    for ``q (..., 6)`` rad: the arm's links run between consecutive origins."""
    return _batched(_joint_origins, _batch(q, 1, "q", "6"), [(q, (6,))])[0]


@jax.jit
def _fk(q):
    T = _dh(q[..., 0], 0)
    for i in range(1, 6):
        T = _compose(T, _dh(q[..., i], i))
    return (_to_matrix(T, q[..., 0]),)


def fk(q):
    """``T_base_flange (..., 4, 4)`` for joint angles ``q (..., 6)`` in radians."""
    return _batched(_fk, _batch(q, 1, "q", "6"), [(q, (6,))])[0]


def _wrap(angle):
    """Angle in [-pi, pi] (arithmetic, no transcendental functions)."""
    return angle - 2 * np.pi * jnp.round(angle / (2 * np.pi))


def _branches(T, q6_free):
    """The 8 analytic solutions ``(8, 6, B)`` and their existence ``(8, B)`` for ``T_base_flange (4, 4, B)``
    (batch last: each entry is a contiguous array, which makes the elementwise kernel about 1.4x faster).

    Branch index = 4 * shoulder + 2 * wrist + elbow (0 = the + sign); the branches are broadcast axes.
    """
    a2, a3, d4, d6 = DH_A[1], DH_A[2], DH_D[3], DH_D[5]
    sign = jnp.array([1.0, -1.0], T.dtype)[:, None]
    M = [[T[i, j] for j in range(4)] for i in range(3)]
    p05 = [M[i][3] - d6 * M[i][2] for i in range(3)]
    r = jnp.hypot(p05[0], p05[1])
    psi = jnp.arccos(jnp.clip(d4 / jnp.maximum(r, 1e-12), -1.0, 1.0))
    q1 = jnp.arctan2(p05[1], p05[0]) + np.pi / 2 + sign * psi  # (2, B)
    s1, c1 = jnp.sin(q1), jnp.cos(q1)
    # z1 = (sin q1, -cos q1, 0) is the joint 2-4 axis; R^T z1 = (cos q6 sin q5, -sin q6 sin q5, cos q5)
    z1_in_6 = [M[0][j] * s1 - M[1][j] * c1 for j in range(3)]
    q5 = sign[:, None] * jnp.arccos(jnp.clip(z1_in_6[2], -1.0, 1.0))  # (2 wrist, 2 shoulder, B)
    c5 = jnp.broadcast_to(jnp.clip(z1_in_6[2], -1.0, 1.0), q5.shape)
    s5 = sign[:, None] * jnp.sqrt(jnp.maximum(1.0 - c5 * c5, 0.0))  # sin q5
    singular = jnp.abs(s5) < 1e-6
    s5_safe = jnp.where(singular, 1.0, s5)
    q6 = jnp.where(singular, q6_free, jnp.arctan2(-z1_in_6[1] / s5_safe, z1_in_6[0] / s5_safe))
    shape = q5.shape
    T01 = _dh(None, 0, (jnp.broadcast_to(c1, shape), jnp.broadcast_to(s1, shape)))
    T46 = _compose(_dh(None, 4, (c5, s5)), _dh(q6, 5))
    T14 = _compose(_compose(_invert(T01), M), _invert(T46))
    x, y, r00, r10 = T14[0][3], T14[1][3], T14[0][0], T14[1][0]
    c3_raw = (x * x + y * y - a2 * a2 - a3 * a3) / (2 * a2 * a3)
    c3 = jnp.clip(c3_raw, -1.0, 1.0)
    s3 = sign[:, None, None] * jnp.sqrt(1.0 - c3 * c3)
    q3 = jnp.arctan2(s3, c3)  # (2 elbow, 2 wrist, 2 shoulder, B)
    q2 = jnp.arctan2(y, x) - jnp.arctan2(a3 * s3, a2 + a3 * c3)
    q4 = jnp.arctan2(r10, r00) - q2 - q3
    full = q3.shape
    q = jnp.stack([jnp.broadcast_to(v, full) for v in (q1, q2, q3, q4, q5, q6)])  # (6, elbow, wrist, shoulder, B)
    q = jnp.transpose(q, (3, 2, 1, 0, 4)).reshape(8, 6, -1)
    exists = (r >= abs(d4)) & (jnp.abs(c3_raw) <= 1.0 + ELBOW_TOLERANCE)
    exists = jnp.transpose(jnp.broadcast_to(exists, full), (2, 1, 0, 3)).reshape(8, -1)
    return _wrap(q), exists


def _is_rigid(T):
    R = T[:, :3, :3]
    err = jnp.abs(jnp.einsum("bji,bjk->bik", R, R, precision="highest") - jnp.eye(3, dtype=T.dtype)).max(axis=(-1, -2))
    return (err < RIGID_TOLERANCE) & (jnp.linalg.det(R) > 0)


def _nearest_alias(q, q_near, lower, upper):
    """Move each joint of ``q`` by a multiple of 2 pi to the value nearest ``q_near`` inside [lower, upper];
    returns (q, ok), ok = such an alias exists for every joint (axis -2 holds the 6 joints)."""
    two_pi = 2 * np.pi
    q = q + two_pi * jnp.round((q_near - q) / two_pi)
    q = jnp.where(q > upper, q - two_pi, jnp.where(q < lower, q + two_pi, q))
    return q, jnp.all((q >= lower) & (q <= upper), axis=-2)


@jax.jit
def _ik(T, q_near, limits):
    """``T (B, 4, 4)``, ``q_near (B, 6)`` -> q (B, 8, 6), valid (B, 8)."""
    q, exists = _branches(jnp.transpose(T, (1, 2, 0)), q_near[:, 5])  # (8, 6, B), (8, B)
    q, inside = _nearest_alias(q, q_near.T, limits[:, :1], limits[:, 1:])
    return jnp.transpose(q, (2, 0, 1)), (exists & inside & _is_rigid(T)).T


def ik(T_base_flange, q_near=None, joint_limits=JOINT_LIMITS):
    """All closed-form solutions for flange poses ``T_base_flange (..., 4, 4)`` (metres).

    q_near:       ``(6,)`` or ``(..., 6)`` joints (rad) the aliases are chosen near; default zeros
    joint_limits: ``(6, 2)`` [lower, upper] per joint, rad

    Returns ``q (..., 8, 6)`` in radians and ``valid (..., 8)`` bool (see the module docstring).
    """
    T = _as_array(T_base_flange)
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise ValueError(f"T_base_flange: expected shape (..., 4, 4), got {T.shape}")
    q_near = np.zeros(6, T.dtype) if q_near is None else _as_array(q_near)
    if q_near.shape[-1:] != (6,):
        raise ValueError(f"q_near: expected shape (..., 6), got {q_near.shape}")
    limits = np.asarray(joint_limits, T.dtype)
    if limits.shape != (6, 2):
        raise ValueError(f"joint_limits: expected shape (6, 2), got {limits.shape}")
    return _batched(_ik, T.shape[:-2], [(T, (4, 4)), (q_near, (6,))], limits)


def closest(q, valid, q_current):
    """The valid solution nearest ``q_current`` (max-norm joint distance, the time a move takes).

    q: ``(..., 8, 6)`` and valid ``(..., 8)`` from ``ik``; q_current ``(6,)`` or ``(..., 6)`` rad.
    Returns ``q (..., 6)``, ``found (...)`` bool and ``cost (...)`` (rad; inf where none is valid).
    """
    batch = _batch(q, 2, "q", "8, 6")
    return _batched(_closest, batch, [(q, (8, 6)), (valid, (8,)), (q_current, (6,))])


def warm_up(max_rows: int = 4096) -> None:
    """Compile ``ik``, ``closest``, ``fk`` and ``joint_origins`` on NumPy input for every padded batch size up
    to ``max_rows`` (``selgrasp.Planner``: a planner's later batches, whatever their size, compile nothing)."""
    size = FEWEST_ROWS
    while size <= padded_size(max_rows):
        q = np.zeros((size, 6), np.float32)
        q_all, ok = ik(np.tile(np.eye(4, dtype=np.float32), (size, 1, 1)), q_near=q)
        closest(q_all, ok, q)
        fk(q)
        joint_origins(q)
        size *= 2


def branch(q) -> np.ndarray:
    """``(...)`` int, 0-7: which of ``ik``'s 8 solutions joints ``q (..., 6)`` (rad) are, for their own flange
    pose (the solution nearest ``q``). Joints that move continuously, clear of singularities, keep their
    branch: every waypoint of a linear move (``robot.paths``) is on its start's."""
    q = np.asarray(q, np.float64)
    q_all, ok = ik(np.asarray(fk(q), np.float64), q_near=q)
    return np.argmin(np.where(ok, np.abs(q_all - q[..., None, :]).max(axis=-1), np.inf), axis=-1)


@jax.jit
def _closest(q, valid, q_current):
    distance = jnp.abs(q - q_current[..., None, :]).max(axis=-1)
    distance = jnp.where(valid, distance, jnp.inf)
    best = jnp.argmin(distance, axis=-1)
    q_best = jnp.take_along_axis(q, best[..., None, None], axis=-2)[..., 0, :]
    cost = jnp.take_along_axis(distance, best[..., None], axis=-1)[..., 0]
    return q_best, jnp.isfinite(cost), cost
