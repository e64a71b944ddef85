"""graspnetAPI rows and Contact-GraspNet-style npz: round trips and clear errors."""

import numpy as np
import pytest
from conftest import random_poses

from selgrasp.interop import (
    contact_points,
    from_graspnet_rows,
    load_contact_graspnet,
    save_contact_graspnet,
    to_graspnet_rows,
)
from selgrasp.robot.grippers import load_gripper

GRIPPER = load_gripper()


def test_graspnet_rows_round_trip_and_put_approach_on_x():
    rng = np.random.default_rng(0)
    poses, widths, scores = random_poses(rng, 9), rng.uniform(0, 0.14, 9), rng.uniform(0, 1, 9)
    rows = to_graspnet_rows(poses, widths, scores, GRIPPER, object_id=7)
    assert rows.shape == (9, 17)
    np.testing.assert_allclose(rows[:, 0], scores)  # the 17-column layout: score, width, height, depth, R, t, id
    np.testing.assert_allclose(rows[:, 1], widths)
    assert np.all(rows[:, 2] == 0.03) and np.all(rows[:, 16] == 7)
    R_gn = rows[:, 4:13].reshape(-1, 3, 3)
    np.testing.assert_allclose(R_gn[:, :, 0], poses[:, :3, 2])  # graspnet x = our approach z
    np.testing.assert_allclose(R_gn[:, :, 1], poses[:, :3, 0])  # graspnet y = our closing x
    np.testing.assert_allclose(rows[:, 13:16], poses[:, :3, 3] + GRIPPER.tcp_depth * poses[:, :3, 2])  # the centre
    back, w, s = from_graspnet_rows(rows, GRIPPER)
    np.testing.assert_allclose(back, poses, atol=1e-12)
    np.testing.assert_allclose(w, widths)
    np.testing.assert_allclose(s, scores)


def test_graspnet_depth_puts_the_fingertips_where_they_are():
    """graspnetAPI draws the fingertips at t + depth along its approach: that must be where the gripper's
    meshes reach, at every width (the 2F-140's pads go deeper as they close)."""
    rng = np.random.default_rng(2)
    poses, widths = random_poses(rng, 5), np.array([0.0, 0.03, 0.07, 0.11, 0.14])
    rows = to_graspnet_rows(poses, widths, np.ones(5), GRIPPER)
    drawn_tips = rows[:, 13:16] + rows[:, 3:4] * rows[:, 4:13].reshape(-1, 3, 3)[:, :, 0]
    for pose, width, tip in zip(poses, widths, drawn_tips, strict=True):
        farthest = max(p.bounds[1, 2] for p in GRIPPER.collision_parts(width))  # along our +z
        np.testing.assert_allclose((tip - pose[:3, 3]) @ pose[:3, 2], farthest, atol=1e-9)
    assert np.all(rows[:, 3] > 0.03)  # past the grasp centre, not a fixed 0.02
    foreign = rows.copy()
    foreign[:, 3] = 0.02  # another tool's grasp: its fingertips 2 cm past t
    placed, _, _ = from_graspnet_rows(foreign, GRIPPER)
    tips = placed[:, :3, 3] + GRIPPER.fingertip_depth(widths)[:, None] * placed[:, :3, 2]
    np.testing.assert_allclose(tips, rows[:, 13:16] + 0.02 * poses[:, :3, 2], atol=1e-9)


def test_graspnet_rows_errors():
    with pytest.raises(ValueError, match=r"\(G, 17\)"):
        from_graspnet_rows(np.zeros((3, 16)), GRIPPER)
    with pytest.raises(ValueError, match="rigid"):
        from_graspnet_rows(np.hstack([np.ones((2, 1)), np.full((2, 1), 0.05), np.ones((2, 15))]), GRIPPER)
    with pytest.raises(ValueError, match="widths"):
        from_graspnet_rows(np.ones((2, 17)), GRIPPER)


def test_contact_graspnet_npz_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    poses, widths, scores = random_poses(rng, 5), rng.uniform(0, 0.08, 5), rng.uniform(0, 1, 5)
    save_contact_graspnet(tmp_path / "g.npz", poses, widths, scores, GRIPPER)
    back, w, s = load_contact_graspnet(tmp_path / "g.npz", GRIPPER)
    np.testing.assert_allclose(back, poses, atol=1e-12)
    np.testing.assert_allclose(w, widths)
    np.testing.assert_allclose(s, scores)
    with np.load(tmp_path / "g.npz") as data:
        np.testing.assert_allclose(data["contact_pts"], contact_points(poses, widths, GRIPPER))


def test_a_contact_graspnet_grasp_of_another_gripper_is_placed_by_its_contact(tmp_path):
    """A Franka grasp (Contact-GraspNet's gripper: base 0.1034 m behind the pads) read for the 2F-140: our
    pads close on the file's contact along the file's axes."""
    rng = np.random.default_rng(3)
    franka = load_gripper("franka_panda")
    poses, widths = random_poses(rng, 4), rng.uniform(0.01, 0.07, 4)
    save_contact_graspnet(tmp_path / "franka.npz", poses, widths, np.ones(4), franka)
    ours, w, _ = load_contact_graspnet(tmp_path / "franka.npz", GRIPPER)
    np.testing.assert_allclose(ours[:, :3, :3], poses[:, :3, :3])
    np.testing.assert_allclose(contact_points(ours, w, GRIPPER), contact_points(poses, widths, franka), atol=1e-12)
    assert np.all(np.linalg.norm(ours[:, :3, 3] - poses[:, :3, 3], axis=1) > 0.05)  # the 2F-140 sits farther back
    as_they_are = tmp_path / "bare.npz"
    np.savez(as_they_are, pred_grasps_cam=poses, scores=np.ones(4), gripper_openings=widths)
    np.testing.assert_allclose(load_contact_graspnet(as_they_are, GRIPPER)[0], poses)


def test_contact_graspnet_errors(tmp_path):
    np.savez(tmp_path / "dicts.npz", pred_grasps_cam=np.array({1: np.eye(4)[None]}, dtype=object),
             scores=np.array({1: np.ones(1)}, dtype=object), gripper_openings=np.array({1: np.ones(1)}, dtype=object))
    with pytest.raises(ValueError, match="per-segment dicts"):
        load_contact_graspnet(tmp_path / "dicts.npz", GRIPPER)
    np.savez(tmp_path / "partial.npz", pred_grasps_cam=np.eye(4)[None])
    with pytest.raises(ValueError, match="missing arrays"):
        load_contact_graspnet(tmp_path / "partial.npz", GRIPPER)
    with pytest.raises(FileNotFoundError):
        load_contact_graspnet(tmp_path / "none.npz", GRIPPER)
