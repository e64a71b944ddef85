"""The weight-free antipodal generator: reproducible, valid frames, the friction-cone test holds."""

import jax
import numpy as np
import pytest

import selgrasp
from selgrasp.config import AntipodalConfig
from selgrasp.models import AntipodalGenerator, GraspGenerator

RADIUS, HEIGHT = 0.025, 0.08


@pytest.fixture(scope="module")
def cylinder():
    """A full (all-round) cylinder cloud at 0.5 m from the camera, axis along camera y, exact normals."""
    rng = np.random.default_rng(0)
    phi, y = rng.uniform(0, 2 * np.pi, 1024), rng.uniform(-HEIGHT / 2, HEIGHT / 2, 1024)
    normals = np.stack([np.cos(phi), np.zeros_like(phi), np.sin(phi)], axis=1)
    points = RADIUS * normals + np.stack([np.zeros_like(y), y, np.full_like(y, 0.5)], axis=1)
    return points.astype(np.float32), normals.astype(np.float32)


@pytest.fixture(scope="module")
def generator():
    return AntipodalGenerator(selgrasp.load_gripper(), AntipodalConfig(num_candidates=300))


def test_is_a_grasp_generator(generator):
    assert isinstance(generator, GraspGenerator)


def test_same_key_same_grasps_other_key_other_grasps(generator, cylinder):
    points, normals = cylinder
    valid = np.ones(len(points), bool)
    a = generator(jax.random.key(0), points, valid, normals)
    b = generator(jax.random.key(0), points, valid, normals)
    c = generator(jax.random.key(1), points, valid, normals)
    np.testing.assert_array_equal(np.asarray(a.poses), np.asarray(b.poses))
    assert not np.allclose(np.asarray(a.poses), np.asarray(c.poses))


def test_grasps_are_rigid_antipodal_and_fit_the_gripper(generator, cylinder):
    points, normals = cylinder
    gripper = generator.gripper
    grasps = generator(jax.random.key(2), points, np.ones(len(points), bool), normals)
    poses, widths, scores, valid = (np.asarray(a) for a in grasps[:4])
    assert valid.mean() > 0.9 and not np.isnan(poses).any()
    R = poses[valid, :3, :3]
    np.testing.assert_allclose(np.einsum("gji,gjk->gik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)
    assert np.all(np.linalg.det(R) > 0)
    assert np.all((scores >= 0) & (scores <= 1)) and np.all(scores[~valid] == 0)
    assert np.all(widths[valid] <= gripper.max_width + 1e-6)
    # friction cone: the closing axis is within atan(mu) of the cylinder's normal plane
    closing = R[:, :, 0]
    assert np.all(np.abs(closing[:, 1]) <= np.sin(np.arctan(generator.config.friction)) + 1e-4)
    # the pads' centre lies within depth_range of a point between the contacts, i.e. near the axis
    pad_depth = np.asarray(gripper.finger_offset(widths[valid]))[:, 2]  # where the pads are at that opening
    tcp = poses[valid, :3, 3] + pad_depth[:, None] * R[:, :, 2]
    off_axis = np.hypot(tcp[:, 0], tcp[:, 2] - 0.5)
    assert np.all(off_axis <= RADIUS + max(map(abs, generator.config.depth_range)) + 1e-4)
    # the approach is perpendicular to the closing axis, within max_approach_spread of the viewing ray
    approach = R[:, :, 2]
    np.testing.assert_allclose(np.sum(approach * closing, axis=1), 0.0, atol=1e-5)
    view = tcp / np.linalg.norm(tcp, axis=1, keepdims=True)
    across = view - np.sum(view * closing, axis=1, keepdims=True) * closing
    clear = np.linalg.norm(across, axis=1) > 0.5
    across = across[clear] / np.linalg.norm(across[clear], axis=1, keepdims=True)
    spread = np.arccos(np.clip(np.sum(across * approach[clear], axis=1), -1, 1))
    assert clear.sum() > 50 and spread.max() <= generator.config.max_approach_spread + np.radians(10)  # ray at the pads


def test_without_normals_it_estimates_them(generator, cylinder):
    points, _ = cylinder
    grasps = generator(jax.random.key(3), points, np.ones(len(points), bool))
    assert np.asarray(grasps.valid).any()


def _sphere(n=2048, radius=0.03, centre=(0.0, 0.0, 0.5)):
    rng = np.random.default_rng(1)
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return (radius * normals + centre).astype(np.float32), normals.astype(np.float32)


def test_a_support_normal_keeps_closing_axes_near_level(generator):
    points, normals = _sphere()
    up = np.array([0.0, -1.0, 0.0], np.float32)  # camera -y: up in the image
    key, valid = jax.random.key(4), np.ones(len(points), bool)
    free = generator(key, points, valid, normals)
    level = generator(key, points, valid, normals, support_normal=up)
    rise = lambda g: np.abs(np.asarray(g.poses)[np.asarray(g.valid), :3, 0] @ up)  # noqa: E731
    limit = np.sin(generator.config.max_axis_tilt)
    assert rise(free).max() > limit + 0.1
    assert np.asarray(level.valid).sum() > 100 and rise(level).max() <= limit + 1e-5


def test_flat_pads_open_to_the_outermost_points_under_them(generator):
    """A box's side faces seen edge-on: every grasp across the box opens to its size + the clearance."""
    rng = np.random.default_rng(2)
    half = np.array([0.02, 0.03, 0.02])  # m; camera looks along +z at the box centred 0.5 m away
    side = rng.uniform(-1, 1, (2048, 3)) * half
    axis = rng.integers(0, 2, 2048) * 2  # faces normal to x or z (seen side-on and head-on)
    sign = rng.choice([-1.0, 1.0], 2048)
    side[np.arange(2048), axis] = sign * half[axis]
    normals = np.zeros((2048, 3), np.float32)
    normals[np.arange(2048), axis] = sign
    points = (side + [0.0, 0.0, 0.5]).astype(np.float32)
    grasps = generator(jax.random.key(5), points, np.ones(2048, bool), normals)
    valid = np.asarray(grasps.valid)
    closing = np.asarray(grasps.poses)[valid, :3, 0]
    across_x = np.abs(closing[:, 0]) > 0.999
    assert across_x.sum() > 50
    expected = 2 * half[0] + generator.config.width_clearance
    np.testing.assert_allclose(np.asarray(grasps.widths)[valid][across_x], expected, atol=1e-3)


def test_bad_inputs(generator, cylinder):
    points, normals = cylinder
    with pytest.raises(ValueError, match="points, valid"):
        generator(jax.random.key(0), points[:, :2], np.ones(len(points), bool))
    with pytest.raises(ValueError, match="normals"):
        generator(jax.random.key(0), points, np.ones(len(points), bool), normals[:10])
    with pytest.raises(ValueError, match="support_normal"):
        generator(jax.random.key(0), points, np.ones(len(points), bool), normals, support_normal=[0.0, 2.0, 0.0])


def test_with_a_support_normal_approaches_descend_at_least_the_minimum(generator):
    points, normals = _sphere()
    up = np.array([0.0, -1.0, 0.0], np.float32)  # camera -y: up in the image; the camera looks level
    key, valid = jax.random.key(6), np.ones(len(points), bool)
    descent = lambda g: -np.asarray(g.poses)[np.asarray(g.valid), :3, 2] @ up  # noqa: E731
    free = generator(key, points, valid, normals)
    level = generator(key, points, valid, normals, support_normal=up)
    assert descent(free).min() < 0.0  # without the support, some approach from below
    minimum = np.sin(generator.config.min_approach_descent)
    assert np.asarray(level.valid).sum() > 100 and descent(level).min() >= minimum - 1e-4
    axes = np.asarray(level.poses)[:, :3, :3]  # still a rotation
    np.testing.assert_allclose(axes.transpose(0, 2, 1) @ axes, np.broadcast_to(np.eye(3), axes.shape), atol=1e-4)


def test_from_above_a_lying_rod_is_grasped_across_with_the_fingertips_over_the_table():
    """A marker-like rod (12 mm across) lying on a table, seen from 0.6 m at 45 degrees with D435-like noise on
    its visible half: the sampler, told the table's normal, closes across it from above."""
    rng = np.random.default_rng(3)
    a = np.radians(45.0)
    up = np.array([0.0, -np.cos(a), -np.sin(a)])  # the table's normal, towards the camera
    along = np.array([1.0, 0.0, 0.0])
    across = np.cross(up, along)
    centre = np.array([0.0, 0.0, 0.6]) + 0.006 * up  # the rod's axis, 6 mm over the table
    phi, s = rng.uniform(0, 2 * np.pi, 4000), rng.uniform(-0.06, 0.06, 4000)
    normals = np.cos(phi)[:, None] * across + np.sin(phi)[:, None] * up
    points = centre + s[:, None] * along + 0.006 * normals
    seen = np.sum(normals * points, axis=1) < 0  # the half facing the camera
    points = points[seen] + rng.normal(0, 0.001, (seen.sum(), 3))
    generator = AntipodalGenerator(selgrasp.load_gripper(), AntipodalConfig(num_candidates=600))
    grasps = generator(jax.random.key(7), points.astype(np.float32), np.ones(len(points), bool), None,
                       up.astype(np.float32))
    good = np.asarray(grasps.valid) & (np.asarray(grasps.scores) > 0.8)
    assert good.sum() > 20
    poses = np.asarray(grasps.poses)[good]
    assert np.all(np.abs(poses[:, :3, 0] @ along) < 0.5)  # across the rod, not along it
    assert np.all(poses[:, :3, 2] @ up < 0)  # from above
    codes = np.asarray(grasps.rejected)
    assert np.all((codes == 0) == np.asarray(grasps.valid)) and set(np.unique(codes)) <= {0, 1, 2, 3}


def test_centring_ranks_grasps_off_the_objects_centroid_lower_and_leaves_the_scores(cylinder):
    points, normals = cylinder
    valid, key = np.ones(len(points), bool), jax.random.key(8)
    gripper = selgrasp.load_gripper()
    plain = AntipodalGenerator(gripper, AntipodalConfig(num_candidates=300, centring=0.0))(key, points, valid,
                                                                                         normals)
    centred = AntipodalGenerator(gripper, AntipodalConfig(num_candidates=300, centring=0.5))(key, points, valid,
                                                                                          normals)
    np.testing.assert_array_equal(np.asarray(centred.valid), np.asarray(plain.valid))  # the same candidates
    np.testing.assert_array_equal(np.asarray(centred.scores), np.asarray(plain.scores))  # stage 10's threshold
    np.testing.assert_array_equal(np.asarray(plain.priority), np.asarray(plain.scores))
    ok = np.asarray(plain.valid)
    ratio = np.asarray(centred.priority)[ok] / np.maximum(np.asarray(plain.scores)[ok], 1e-9)
    poses = np.asarray(plain.poses)[ok]
    pads = poses[:, :3, 3] + 0.2 * poses[:, :3, 2]  # near the pads' centre along the approach
    along_axis = np.abs(pads[:, 1])  # the cylinder's axis runs along camera y through its centroid at y = 0
    assert np.all((ratio >= 0.5 - 1e-6) & (ratio <= 1 + 1e-6))
    assert ratio[along_axis > 0.03].mean() < ratio[along_axis < 0.01].mean()  # off the centroid: lower
