"""Stage 10 (score and orientation) against float64 SciPy rotations; the analytic plane against mesh vertices."""

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import random_poses
from scipy.spatial.transform import Rotation

import selgrasp
from selgrasp.kernels.orientation import orientation_angles, stage10_mask
from selgrasp.kernels.plane import plane_collisions

RZ_PI = np.diag([-1.0, -1.0, 1.0])


def reference_angles(poses, R_current):
    R = poses[:, :3, :3]
    approach = np.arccos(np.clip(R[:, :, 2] @ R_current[:, 2], -1, 1))
    relative = np.einsum("ji,gjk->gik", R_current, R)
    direct = Rotation.from_matrix(relative).magnitude()
    twin = Rotation.from_matrix(relative @ RZ_PI).magnitude()
    return approach, np.minimum(direct, twin)


def test_angles_match_scipy_and_the_finger_twin_is_the_same_grasp():
    rng = np.random.default_rng(0)
    poses = random_poses(rng, 257)
    R_current = Rotation.random(random_state=1).as_matrix()
    approach, rotation = map(np.asarray, orientation_angles(jnp.asarray(poses, jnp.float32),
                                                            jnp.asarray(R_current, jnp.float32)))
    ref_approach, ref_rotation = reference_angles(poses, R_current)
    np.testing.assert_allclose(approach, ref_approach, atol=2e-3)
    np.testing.assert_allclose(rotation, ref_rotation, atol=2e-3)
    twins = poses.copy()
    twins[:, :3, :3] = poses[:, :3, :3] @ RZ_PI
    _, rotation_twin = orientation_angles(jnp.asarray(twins, jnp.float32), jnp.asarray(R_current, jnp.float32))
    np.testing.assert_allclose(np.asarray(rotation_twin), rotation, atol=2e-3)


def test_stage10_ands_valid_score_and_orientation():
    rng = np.random.default_rng(1)
    poses = random_poses(rng, 200)
    scores = rng.uniform(0, 1, 200)
    scores[:5] = 0.8  # not above the threshold
    valid = rng.random(200) > 0.2
    R_current = np.eye(3)
    keep, score_ok, orientation_ok, approach, rotation = map(np.asarray, stage10_mask(
        valid, scores, poses.astype(np.float32), R_current, 0.8, np.radians(60), np.radians(90)))
    ref_approach, ref_rotation = reference_angles(poses, R_current)
    expected = valid & (scores > 0.8) & (ref_approach <= np.radians(60)) & (ref_rotation <= np.radians(90))
    borderline = (np.abs(ref_approach - np.radians(60)) < 1e-3) | (np.abs(ref_rotation - np.radians(90)) < 1e-3)
    np.testing.assert_array_equal(keep[~borderline], expected[~borderline])
    assert not keep[:5].any() and not keep[~valid].any()
    assert 0 < keep.sum() < 200


@pytest.mark.parametrize("name", ["robotiq_2f140", "franka_panda"])
def test_plane_collisions_match_the_mesh_vertices(name):
    gripper = selgrasp.load_gripper(name)
    rng = np.random.default_rng(2)
    poses = random_poses(rng, 64, spread=0.2)
    widths = rng.uniform(0, gripper.max_width, 64)
    normal = np.array([0.2, -0.3, 0.93])
    plane = np.append(normal / np.linalg.norm(normal), 0.05)
    fixed, finger = gripper.hull_vertices()
    ours = np.asarray(plane_collisions(jnp.asarray(poses, jnp.float32), jnp.asarray(widths, jnp.float32),
                                       fixed, finger, gripper.sdf(), jnp.asarray(plane, jnp.float32), 0.003))
    heights = []
    for T, w in zip(poses, widths, strict=True):
        vertices = np.concatenate([p.vertices for p in gripper.collision_parts(w)])
        heights.append((vertices @ T[:3, :3].T + T[:3, 3]) @ plane[:3] + plane[3])
    lowest = np.array([h.min() for h in heights])
    clear = np.abs(lowest - 0.003) > 1e-4
    np.testing.assert_array_equal(ours[clear], (lowest < 0.003)[clear])
    assert 0 < ours.sum() < 64
