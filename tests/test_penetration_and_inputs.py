"""Gradients, NaN safety, JAX embedding, and the documented answers to bad or degenerate input."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import BACKENDS, poses_placing_point_at, random_poses

import selgrasp
from selgrasp.kernels import _collision_jax


@pytest.fixture(scope="module")
def case():
    rng = np.random.default_rng(21)
    gripper = selgrasp.load_gripper()
    points = rng.uniform(-0.12, 0.12, (400, 3))
    poses = random_poses(rng, 6, spread=0.05)
    widths = rng.uniform(0.03, 0.12, 6)
    return gripper, poses, points, widths


def _directional_fd(f, x, direction, eps):
    return (f(x + eps * direction) - f(x - eps * direction)) / (2 * eps)


def test_gradients_match_central_differences(case):
    gripper, poses, points, widths = case
    margin = 0.01
    rng = np.random.default_rng(0)
    P, X, W = (jnp.asarray(a, jnp.float32) for a in (poses, points, widths))

    def total(P, X, W):
        return selgrasp.penetration_cost(P, X, gripper, W, margin).sum()

    assert float(total(P, X, W)) > 0
    gP, gX, gW = jax.grad(total, argnums=(0, 1, 2))(P, X, W)
    # translations of the poses, the points and the widths, each along a random direction
    dT = np.zeros(poses.shape, np.float32)
    dT[:, :3, 3] = rng.normal(size=(len(poses), 3))
    dX = rng.normal(size=points.shape).astype(np.float32)
    dW = rng.normal(size=widths.shape).astype(np.float32)
    checks = [
        (lambda t: total(P + t * dT, X, W), np.sum(np.asarray(gP) * dT)),
        (lambda t: total(P, X + t * dX, W), np.sum(np.asarray(gX) * dX)),
        (lambda t: total(P, X, W + t * dW), np.sum(np.asarray(gW) * dW)),
    ]
    for f, analytic in checks:
        fd = _directional_fd(lambda t, f=f: float(f(t)), 0.0, 1.0, 1e-5)  # well inside one 1.5 mm cell
        assert analytic == pytest.approx(fd, rel=0.05, abs=1e-6)


def test_no_nan_on_surface_far_away_and_at_width_zero():
    gripper = selgrasp.load_gripper()
    pad_face = gripper.finger_transforms(0.0)[0][:3, 3]
    q = np.array([pad_face, [0.0, 0.0, 0.090], [1e3, -1e3, 1e3], [0.0, 0.0, 0.0425]])  # faces, far, body top
    poses = poses_placing_point_at(q)
    W = jnp.zeros(len(q), jnp.float32)

    def total(P, X, W):
        return selgrasp.penetration_cost(P, X, gripper, W, 0.005).sum()

    value, grads = jax.value_and_grad(total, argnums=(0, 1, 2))(jnp.asarray(poses, jnp.float32),
                                                                jnp.zeros((1, 3), jnp.float32), W)
    assert np.isfinite(float(value)) and all(np.all(np.isfinite(np.asarray(g))) for g in grads)
    for backend in BACKENDS:
        hit = selgrasp.check_collisions(poses, np.zeros((1, 3)), gripper, np.zeros(len(q)), backend=backend)
        assert not hit[2]  # 1 km away


def test_inside_jit_with_valid_masks(case):
    gripper, poses, points, widths = case
    sdf = _collision_jax.prepare(gripper.sdf())
    want = selgrasp.check_collisions(poses, points[:300], gripper, widths, backend="numpy")

    @jax.jit
    def padded(P, X, W, gv, pv):
        return _collision_jax.collision_mask(sdf, P, W, X, 0.0, gv, pv)

    P = jnp.concatenate([jnp.asarray(poses, jnp.float32), jnp.tile(jnp.eye(4), (2, 1, 1))])
    W = jnp.concatenate([jnp.asarray(widths, jnp.float32), jnp.zeros(2)])
    gv = jnp.arange(8) < 6
    pv = jnp.arange(400) < 300
    got = np.asarray(padded(P, jnp.asarray(points, jnp.float32), W, gv, pv))
    np.testing.assert_array_equal(got[:6], want)
    assert not got[6:].any()
    # vmap over scenes, as a user embedding the kernel would
    batched = jax.vmap(lambda X: _collision_jax.collision_mask(sdf, P[:6], W[:6], X))(
        jnp.stack([jnp.asarray(points, jnp.float32), jnp.asarray(points, jnp.float32) + 5.0]))
    np.testing.assert_array_equal(np.asarray(batched[1]), np.zeros(6, bool))


@pytest.mark.parametrize("backend", BACKENDS)
def test_empty_cloud_and_zero_grasps(backend):
    gripper = selgrasp.load_gripper()
    poses = np.tile(np.eye(4), (3, 1, 1))
    assert selgrasp.check_collisions(poses, np.zeros((0, 3)), gripper, backend=backend).tolist() == [False] * 3
    out = selgrasp.check_collisions(np.zeros((0, 4, 4)), np.zeros((5, 3)), gripper, backend=backend)
    assert out.shape == (0,) and out.dtype == bool


def _bad_rotation():
    T = np.tile(np.eye(4), (2, 1, 1))
    T[1, :3, :3] *= 1.01
    return T


def _reflection():
    T = np.tile(np.eye(4), (2, 1, 1))
    T[0, 0, 0] = -1
    return T


def _with(value, index, array):
    array = array.copy()
    array[index] = value
    return array


EYE2 = np.tile(np.eye(4), (2, 1, 1))
PTS = np.zeros((4, 3))


@pytest.mark.parametrize("kwargs, error, words", [
    (dict(poses=np.eye(4)), ValueError, "poses: expected shape (any, 4, 4)"),
    (dict(poses=EYE2.astype(complex)), TypeError, "poses: expected a real float array"),
    (dict(poses=_with(np.nan, (1, 0, 3), EYE2)), ValueError, "poses: must be finite"),
    (dict(poses=_bad_rotation()), ValueError, "poses: expected rigid transforms"),
    (dict(poses=_reflection()), ValueError, "det = -1"),
    (dict(poses=_with(1.0, (0, 3, 0), EYE2)), ValueError, "last row"),
    (dict(points=np.zeros((4, 2))), ValueError, "points: expected shape (any, 3)"),
    (dict(points=_with(np.inf, (2, 1), PTS)), ValueError, "points: must be finite"),
    (dict(points=np.array([["a", "b", "c"]])), TypeError, "points: expected a real float array"),
    (dict(widths=[0.1]), ValueError, "widths: expected shape (2)"),
    (dict(widths=[0.1, 0.2]), ValueError, "widths: expected values in [0, max_width = 0.14]"),
    (dict(widths=[-0.01, 0.1]), ValueError, "widths: expected values in"),
    (dict(margin=0.5), ValueError, "margin: expected 0 <= margin <= gripper.band"),
    (dict(backend="cuda"), ValueError, "backend: expected one of"),
    (dict(gripper="robotiq_2f140"), TypeError, "gripper: expected a GripperModel"),
])
def test_bad_input_is_named(kwargs, error, words):
    args = dict(poses=EYE2, points=PTS, gripper=selgrasp.load_gripper(), widths=None, margin=0.0, backend="numpy")
    args.update(kwargs)
    with pytest.raises(error) as info:
        selgrasp.check_collisions(**args)
    assert words in str(info.value)


def test_the_kernels_take_the_gripper_or_its_sdf():
    gripper = selgrasp.load_gripper()
    poses = np.repeat(np.eye(4)[None], 3, axis=0)
    poses[:, 2, 3] = [-0.2, 0.0, 0.2]  # the base 20 cm past the points, on them, 20 cm short
    for backend in ("numpy", "jax"):
        by_model = selgrasp.check_collisions(poses, PTS, gripper, backend=backend)
        np.testing.assert_array_equal(selgrasp.check_collisions(poses, PTS, gripper.sdf(), backend=backend),
                                      by_model)
    assert by_model.any() and not by_model.all()
    np.testing.assert_array_equal(selgrasp.penetration_cost(poses, PTS, gripper.sdf(), None, 0.01, "numpy"),
                                  selgrasp.penetration_cost(poses, PTS, gripper, None, 0.01, "numpy"))


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_prepared_cloud_gives_the_arrays_verdicts_and_is_prepared_once(case, backend):
    gripper, poses, points, widths = case
    cloud = selgrasp.PointCloud(points)
    for _ in range(2):  # the second check uses the first's device copies
        np.testing.assert_array_equal(selgrasp.check_collisions(poses, cloud, gripper, widths, 0.005, backend),
                                      selgrasp.check_collisions(poses, points, gripper, widths, 0.005, backend))
    cost = selgrasp.penetration_cost(poses, cloud, gripper, widths, 0.01, backend)
    np.testing.assert_allclose(cost, selgrasp.penetration_cost(poses, points, gripper, widths, 0.01, backend),
                               rtol=1e-6)
    assert np.asarray(cost).max() > 0
    if backend == "jax":
        first = cloud.jax_arrays()[0]
        selgrasp.check_collisions(poses[:2], cloud, gripper, widths[:2], backend="jax")
        assert cloud.jax_arrays()[0] is first and len(cloud.jax_arrays()[1]) >= len(points)
    if backend == "warp":
        assert len(cloud._warp) >= 1  # the buckets (or tiles) it was walked in, kept for the next check


def test_a_prepared_cloud_checks_its_points_once():
    with pytest.raises(ValueError, match="points: expected shape"):
        selgrasp.PointCloud(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="points: must be finite"):
        selgrasp.PointCloud(_with(np.nan, (1, 2), PTS))
    cloud = selgrasp.PointCloud(PTS)
    with pytest.raises(TypeError, match="already a PointCloud"):
        selgrasp.PointCloud(cloud)
    with pytest.raises(ValueError, match="read-only"):
        cloud.points[0, 0] = 1.0  # its device copies would no longer be its points
    empty = selgrasp.PointCloud(np.zeros((0, 3)))
    assert len(cloud) == 4 and selgrasp.check_collisions(EYE2, empty, selgrasp.load_gripper()).tolist() == [False] * 2


def test_bad_input_to_penetration_cost_and_loaders():
    gripper = selgrasp.load_gripper()
    with pytest.raises(ValueError, match="poses: must be finite"):
        selgrasp.penetration_cost(_with(np.nan, (0, 0, 0), EYE2), PTS, gripper)
    with pytest.raises(ValueError, match="gripper: expected one of"):
        selgrasp.load_gripper("robotiq_3f")
    with pytest.raises(ValueError, match="width: expected 0 <= width"):
        gripper.collision_parts(0.2)


def test_a_float32_width_at_the_limit_is_the_limit():
    gripper = selgrasp.load_gripper()
    assert float(np.float32(gripper.max_width)) > gripper.max_width  # 0.14 in float32: 0.14 + 6e-10
    assert gripper.check_width(np.float32(gripper.max_width)) == gripper.max_width
    assert len(gripper.collision_parts(np.float32(gripper.max_width))) == len(gripper.collision_parts(0.1))
    with pytest.raises(ValueError, match="width: expected 0 <= width"):
        gripper.check_width(gripper.max_width + 1e-4)
    with pytest.raises(ValueError, match="width: expected 0 <= width"):
        gripper.check_width(-1e-4)


def test_backend_environment_variable(monkeypatch, case):
    from selgrasp.backend import resolve_backend

    gripper, poses, points, widths = case
    monkeypatch.setenv("SELGRASP_BACKEND", "jax")  # "auto" must resolve before the cost picks its path
    assert isinstance(selgrasp.penetration_cost(poses, points, gripper, widths, 0.01, backend="auto"), jax.Array)

    monkeypatch.setenv("SELGRASP_BACKEND", "numpy")
    assert resolve_backend("auto") == "numpy"
    assert resolve_backend("jax") == "jax"
    monkeypatch.setenv("SELGRASP_BACKEND", "tpu")
    with pytest.raises(ValueError, match="backend: expected one of"):
        resolve_backend()


@pytest.mark.skipif("warp" not in BACKENDS, reason="needs warp-lang (pip install 'selgrasp[warp]')")
def test_warp_kernel_inside_jax_jit(case):
    gripper, poses, points, widths = case
    points = points * 4.0  # a sparser cloud, so that some grasps are free
    want = selgrasp.check_collisions(poses, points[:300], gripper, widths, backend="numpy")
    assert 0 < want.sum() < len(want)
    mask, cost = selgrasp.jax_warp_kernels(gripper, margin=0.01)
    args = (jnp.asarray(poses, jnp.float32), jnp.asarray(widths, jnp.float32), jnp.asarray(points, jnp.float32),
            jnp.arange(len(points)) < 300)
    got = jax.jit(mask)(*args)
    want_margin = selgrasp.check_collisions(poses, points[:300], gripper, widths, margin=0.01, backend="numpy")
    np.testing.assert_array_equal(np.asarray(got), want_margin)
    assert want_margin.sum() >= want.sum()
    want_cost = selgrasp.penetration_cost(poses, points[:300], gripper, widths, 0.01, backend="numpy")
    np.testing.assert_allclose(np.asarray(jax.jit(cost)(*args)), want_cost, rtol=2e-3, atol=1e-7)
    assert want_cost.max() > 0


@pytest.mark.skipif("warp" not in BACKENDS, reason="needs warp-lang (pip install 'selgrasp[warp]')")
def test_warp_arrays_in_and_out(case):
    import warp as wp

    gripper, poses, points, widths = case
    wg = selgrasp.warp_gripper(gripper)
    arr = dict(device=wg.device)
    buckets = wg.buckets(wp.array(points.astype(np.float32), dtype=wp.vec3, **arr), (points.min(0), points.max(0)))
    P = wp.array(poses.astype(np.float32), dtype=wp.mat44, **arr)
    W = wp.array(widths.astype(np.float32), dtype=float, **arr)
    np.testing.assert_array_equal(wg.collide(P, W, buckets).numpy().astype(bool),
                                  selgrasp.check_collisions(poses, points, gripper, widths, backend="numpy"))
    np.testing.assert_allclose(wg.penetration(P, W, buckets, 0.01).numpy(),
                               selgrasp.penetration_cost(poses, points, gripper, widths, 0.01, backend="numpy"),
                               rtol=2e-3, atol=1e-7)


def test_the_cost_embeds_in_any_order_of_jit_eager_vmap_and_new_shapes(case):
    """The gripper's grids are made concrete even when the first call is traced: no tracer is cached, so jit,
    eager calls, new shapes, vmap and grad follow each other in any order; shapes are checked under jit."""
    from selgrasp.kernels import collision

    gripper, poses, points, widths = case
    collision._kernel_grids.cache_clear()  # the first use of the grids inside a trace, as in a fresh process
    P, X, W = (jnp.asarray(a, jnp.float32) for a in (poses, points, widths))
    jitted = jax.jit(lambda p, x, w: selgrasp.penetration_cost(p, x, gripper, w, margin=0.01))
    first = jitted(P, X, W)
    eager = selgrasp.penetration_cost(P, X, gripper, W, margin=0.01)
    np.testing.assert_allclose(first, eager, rtol=1e-5, atol=1e-12)
    fewer = selgrasp.penetration_cost(P[:3], X[:100], gripper, W[:3], margin=0.01)  # new shapes, eager
    np.testing.assert_allclose(jitted(P[:3], X[:100], W[:3]), fewer, rtol=1e-5, atol=1e-12)
    mapped = jax.jit(jax.vmap(lambda p: selgrasp.penetration_cost(p, X, gripper, W, margin=0.01)))(P[None])
    np.testing.assert_allclose(mapped[0], first, rtol=1e-5, atol=1e-12)
    grad = jax.jit(jax.grad(lambda p: selgrasp.penetration_cost(p, X, gripper, W, margin=0.01).sum()))(P)
    assert grad.shape == P.shape and bool(jnp.all(jnp.isfinite(grad)))
    assert np.isfinite(np.asarray(selgrasp.penetration_cost(P[:2], X, gripper, W[:2], margin=0.01))).all()
    with pytest.raises(ValueError, match="widths"):
        jitted(P, X, W[:2])


def test_collision_mask_is_pure_and_jits_in_a_callers_program():
    """``selgrasp.collision_mask`` in a user's own jitted function: the valid points alone count."""
    gripper = selgrasp.load_gripper()
    grids = selgrasp.gripper_grids(gripper)
    poses = poses_placing_point_at(np.array([[0.0, 0.0, 0.045], [0.0, 0.0, 0.16]]))  # origin: in the body; between
    points = np.array([[0.0, 0.0, 0.0], [5.0, 5.0, 5.0]])  # the fingers (free); a point far from both
    widths = np.full(2, gripper.max_width)

    @jax.jit
    def free_grasps(P, W, X, keep):
        return ~selgrasp.collision_mask(grids, P, W, X, keep, margin=0.005)

    P, W, X = (jnp.asarray(a, jnp.float32) for a in (poses, widths, points))
    for keep in ([True, True], [False, True]):
        expected = selgrasp.check_collisions(poses, points[np.array(keep)], gripper, widths, margin=0.005,
                                             backend="numpy")
        free = np.asarray(free_grasps(P, W, X, jnp.asarray(keep)))
        np.testing.assert_array_equal(free, ~expected)
    assert list(free) == [True, True] and list(np.asarray(free_grasps(P, W, X, jnp.ones(2, bool)))) == [False, True]
