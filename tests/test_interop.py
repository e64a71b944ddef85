"""graspnetAPI rows and Contact-GraspNet-style npz: round trips and clear errors."""

import numpy as np
import pytest
from conftest import random_poses

from selgrasp.interop import from_graspnet_rows, load_contact_graspnet, save_contact_graspnet, to_graspnet_rows


def test_graspnet_rows_round_trip_and_put_approach_on_x():
    rng = np.random.default_rng(0)
    poses, widths, scores = random_poses(rng, 9), rng.uniform(0, 0.14, 9), rng.uniform(0, 1, 9)
    rows = to_graspnet_rows(poses, widths, scores, tcp_depth=0.172)
    assert rows.shape == (9, 17)
    R_gn = rows[:, 4:13].reshape(-1, 3, 3)
    np.testing.assert_allclose(R_gn[:, :, 0], poses[:, :3, 2])  # graspnet x = our approach z
    np.testing.assert_allclose(R_gn[:, :, 1], poses[:, :3, 0])  # graspnet y = our closing x
    np.testing.assert_allclose(rows[:, 13:16], poses[:, :3, 3] + 0.172 * poses[:, :3, 2])  # the grasp centre
    back, w, s = from_graspnet_rows(rows, tcp_depth=0.172)
    np.testing.assert_allclose(back, poses, atol=1e-12)
    np.testing.assert_allclose(w, widths)
    np.testing.assert_allclose(s, scores)


def test_graspnet_rows_errors():
    with pytest.raises(ValueError, match=r"\(G, 17\)"):
        from_graspnet_rows(np.zeros((3, 16)), 0.1)
    with pytest.raises(ValueError, match="rigid"):
        from_graspnet_rows(np.ones((2, 17)), 0.1)


def test_contact_graspnet_npz_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    poses, widths, scores = random_poses(rng, 5), rng.uniform(0, 0.08, 5), rng.uniform(0, 1, 5)
    save_contact_graspnet(tmp_path / "g.npz", poses, widths, scores)
    back, w, s = load_contact_graspnet(tmp_path / "g.npz")
    np.testing.assert_allclose(back, poses)
    np.testing.assert_allclose(w, widths)
    np.testing.assert_allclose(s, scores)


def test_contact_graspnet_errors(tmp_path):
    np.savez(tmp_path / "dicts.npz", pred_grasps_cam=np.array({1: np.eye(4)[None]}, dtype=object),
             scores=np.array({1: np.ones(1)}, dtype=object), gripper_openings=np.array({1: np.ones(1)}, dtype=object))
    with pytest.raises(ValueError, match="per-segment dicts"):
        load_contact_graspnet(tmp_path / "dicts.npz")
    np.savez(tmp_path / "partial.npz", pred_grasps_cam=np.eye(4)[None])
    with pytest.raises(ValueError, match="missing arrays"):
        load_contact_graspnet(tmp_path / "partial.npz")
    with pytest.raises(FileNotFoundError):
        load_contact_graspnet(tmp_path / "none.npz")
