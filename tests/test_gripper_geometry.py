"""Grid verdicts against exact mesh containment (trimesh), width dependence, user meshes, the SDF cache."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from conftest import BACKENDS, poses_placing_point_at
from scipy.spatial.transform import Rotation

import selgrasp
from selgrasp.kernels import sdf_build

TOLERANCE = 0.0015  # metres: the accuracy the grids promise


def exact_signed_distance(parts: list[trimesh.Trimesh], q: np.ndarray) -> np.ndarray:
    """Signed distance (negative inside) of grasp-frame points to the union of watertight parts."""
    return -np.max([trimesh.proximity.signed_distance(p, q) for p in parts], axis=0)


def probe_points(gripper, width, rng, n_box=1500, n_surface=1500):
    """Points all over the gripper's box, plus points 1.6-4 mm off every part surface (thin pads edge-on too)."""
    parts = gripper.collision_parts(width)
    lo, hi = trimesh.util.concatenate(parts).bounds
    box = rng.uniform(lo - 0.01, hi + 0.01, (n_box, 3))
    near = []
    for part in parts:
        pts, faces = trimesh.sample.sample_surface_even(part, n_surface // len(parts), seed=int(rng.integers(1e9)))
        offset = rng.choice([-1, 1], len(pts)) * rng.uniform(0.0016, 0.004, len(pts))
        near.append(pts + part.face_normals[faces] * offset[:, None])
        near.append(part.vertices + rng.normal(0, 0.003, part.vertices.shape))  # corners and edges
    return np.concatenate([box, *near])


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", ["robotiq_2f140", "robotiq_2f85", "franka_panda"])
def test_verdicts_agree_with_exact_containment(backend, name):
    gripper = selgrasp.load_gripper(name)
    rng = np.random.default_rng(11)
    for width in (0.0, 0.37 * gripper.max_width, gripper.max_width):
        q = probe_points(gripper, width, rng)
        d = exact_signed_distance(gripper.collision_parts(width), q)
        R = Rotation.random(len(q), random_state=5).as_matrix()
        poses = poses_placing_point_at(q, R)
        hit = selgrasp.check_collisions(poses, np.zeros((1, 3)), gripper, np.full(len(q), width), backend=backend)
        deep, clear = d < -TOLERANCE, d > TOLERANCE
        assert deep.sum() > 100 and clear.sum() > 100
        assert hit[deep].all(), f"missed {np.sum(~hit[deep])} points deeper than 1.5 mm, e.g. {q[deep][~hit[deep]][:3]}"
        assert not hit[clear].any(), f"flagged {hit[clear].sum()} points > 1.5 mm outside: {q[clear][hit[clear]][:3]}"


def test_pads_seen_edge_on_and_body_interior():
    gripper = selgrasp.load_gripper()
    w = 0.08
    (T_plus, _) = gripper.finger_transforms(w)
    pad_centre = T_plus[:3, 3] + [0.00375, 0.0, 0.0]  # middle of the 7.5 mm pad
    q = np.array([
        pad_centre,                               # inside the thin pad
        pad_centre + [0.0, 0.0135, 0.0],          # 1.5 mm from the pad's side edge, inside
        pad_centre + [-0.006, 0.0, 0.0],          # 2.25 mm in front of the pad face, in the closing region
        [0.0, 0.0, 0.045],                        # deep in the body
        [0.0, 0.0, 0.16],                         # between the fingers: free
    ])
    hit = selgrasp.check_collisions(poses_placing_point_at(q), np.zeros((1, 3)), gripper, np.full(len(q), w),
                                    backend="numpy")
    np.testing.assert_array_equal(hit, [True, True, False, True, False])


@pytest.mark.parametrize("backend", BACKENDS)
def test_width_dependence(backend):
    """A point 45 mm off the centre line, at pad height: free when open (140 mm), inside a pad at 85 mm."""
    gripper = selgrasp.load_gripper()
    z = 0.19  # inside the pad's z range at both openings
    poses = poses_placing_point_at(np.array([[0.045, 0.0, z], [0.045, 0.0, z], [-0.045, 0.0, z]]))
    hit = selgrasp.check_collisions(poses, np.zeros((1, 3)), gripper, [0.14, 0.085, 0.085], backend=backend)
    np.testing.assert_array_equal(hit, [False, True, True])


def test_collision_parts_are_watertight_and_fingers_mirror():
    gripper = selgrasp.load_gripper()
    parts = gripper.collision_parts(0.1)
    assert all(p.is_watertight and p.volume > 0 for p in parts)
    fingers = parts[len(gripper.fixed_parts):]
    half = len(fingers) // 2
    for a, b in zip(fingers[:half], fingers[half:], strict=True):
        np.testing.assert_allclose(a.bounds[:, 0], -b.bounds[::-1, 0], atol=1e-12)
    pad = fingers[0]
    assert pad.bounds[0, 0] == pytest.approx(0.05)  # inner pad face at width / 2
    # the pads rise as they close (FACTS.md: pad centre 0.177 m open .. 0.201 m closed)
    z_open, z_closed = (gripper.finger_transforms(w)[0][2, 3] for w in (gripper.max_width, 0.0))
    assert 0.165 < z_open < 0.18 and z_closed == pytest.approx(0.201)


def test_user_mesh_with_open_seams_and_two_shells():
    a = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    b = trimesh.creation.box(extents=(0.02, 0.02, 0.06))
    b.apply_translation((0.0, 0.0, 0.08))
    a.faces = a.faces[2:]  # open seam: two triangles missing
    raw = trimesh.Trimesh(np.concatenate([a.vertices[a.faces].reshape(-1, 3), b.vertices[b.faces].reshape(-1, 3)]),
                          np.arange(3 * (len(a.faces) + len(b.faces))).reshape(-1, 3), process=False)  # duplicates
    gripper = selgrasp.GripperModel.from_mesh(raw, max_width=0.05, voxel_size=0.0015)
    q = np.array([[0, 0, 0], [0.015, 0.015, -0.015], [0, 0, 0.1], [0.03, 0, 0], [0, 0, 0.05], [0, 0.02, 0.08]])
    for backend in BACKENDS:
        hit = selgrasp.check_collisions(poses_placing_point_at(q), np.zeros((1, 3)), gripper, backend=backend)
        np.testing.assert_array_equal(hit, [True, True, True, False, False, False])


def test_from_parts_and_mesh_path(tmp_path):
    finger = trimesh.creation.box(extents=(0.01, 0.02, 0.04))
    finger.apply_translation((0.005, 0, 0))
    body = trimesh.creation.box(extents=(0.1, 0.05, 0.05))
    body.apply_translation((0, 0, 0.025))
    gripper = selgrasp.GripperModel.from_parts(
        body, finger, lambda w: np.stack([w / 2, 0 * w, 0.07 + 0 * w], -1), max_width=0.06, tcp_depth=0.07)
    q = np.array([[0.0, 0, 0.07], [0.035, 0, 0.07], [0.025, 0, 0.07]])
    hit = selgrasp.check_collisions(poses_placing_point_at(q), np.zeros((1, 3)), gripper, [0.06, 0.06, 0.04])
    np.testing.assert_array_equal(hit, [False, True, True])
    path = tmp_path / "gripper.stl"
    gripper.collision_mesh(0.06).export(path)
    from_file = selgrasp.GripperModel.from_mesh(path, max_width=0.06)
    assert from_file.tcp_depth == pytest.approx(np.mean(gripper.collision_mesh(0.06).bounds[:, 2]))


def test_sdf_cache_is_reused_and_keyed(tmp_path, monkeypatch):
    monkeypatch.setenv("SELGRASP_CACHE_DIR", str(tmp_path))
    box = trimesh.creation.box(extents=(0.03, 0.03, 0.03))
    a = selgrasp.GripperModel.from_mesh(box, max_width=0.01, voxel_size=0.003)
    sdf = sdf_build.build_gripper_sdf(a)
    files = sorted(tmp_path.glob("*.npz"))
    assert len(files) == 1 and sdf.fixed.values.dtype == np.float16
    again = sdf_build.build_gripper_sdf(a)
    np.testing.assert_array_equal(again.fixed.values, sdf.fixed.values)
    b = selgrasp.GripperModel.from_mesh(box, max_width=0.01, voxel_size=0.004)  # settings changed
    sdf_build.build_gripper_sdf(b)
    assert len(list(tmp_path.glob("*.npz"))) == 2


@pytest.mark.parametrize("cubes", [(0.05, 0.025), (0.02, 0.01)])
def test_covering_spheres_cover_the_geometry(cubes):
    gripper = selgrasp.load_gripper()
    sdf = gripper.sdf()
    fixed = sdf_build.covering_spheres(sdf.fixed, cubes[0])
    finger = sdf_build.covering_spheres(sdf.finger, cubes[1])
    for width in (0.0, 0.14):
        pts = np.concatenate([trimesh.sample.volume_mesh(p, 3000) for p in gripper.collision_parts(width)])
        spheres = [fixed]
        for T in gripper.finger_transforms(width):
            c = np.c_[finger[:, :3], np.ones(len(finger))] @ T.T
            spheres.append(np.c_[c[:, :3], finger[:, 3]])
        s = np.concatenate(spheres)
        covered = (np.linalg.norm(pts[:, None] - s[None, :, :3], axis=-1) <= s[None, :, 3]).any(axis=1)
        assert covered.all()


def test_closed_widths_stop_on_the_points_between_the_pads():
    gripper = selgrasp.load_gripper()
    rng = np.random.default_rng(3)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rotation.random(random_state=4).as_matrix(), [0.1, -0.2, 0.6]
    depth = gripper.pad_depth(0.07)[0]
    local = np.stack([rng.choice([-0.025, 0.021], 200), rng.uniform(-0.005, 0.005, 200), depth + rng.uniform(
        -0.01, 0.01, 200)], -1)  # a 46 mm object between the pads, off the grasp's centre
    far = local + [0.0, 0.1, 0.0]  # beside the pads, across the approach: not between them
    poses, widths = np.stack([T, T]), np.array([0.07, 0.1])
    for points, expected in ((local, [0.046, 0.046]), (far, [0.0, 0.0])):
        world = points @ T[:3, :3].T + T[:3, 3]
        np.testing.assert_allclose(gripper.closed_widths(poses, widths, world), expected, atol=1e-5)  # float32
    fixed = selgrasp.GripperModel.from_mesh(trimesh.creation.box((0.02, 0.02, 0.02)), max_width=0.05)
    np.testing.assert_array_equal(fixed.closed_widths(poses, widths, local), widths)  # it does not close
    with pytest.raises(ValueError, match="points"):
        gripper.closed_widths(poses, widths, local[:, :2])
    with pytest.raises(ValueError, match="poses, widths"):
        gripper.closed_widths(poses, widths[:1], local)


def test_the_pad_sweep_holds_the_points_between_the_pads_in_the_grasp_frame():
    gripper = selgrasp.load_gripper()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rotation.random(random_state=5).as_matrix(), [0.1, -0.2, 0.6]
    depth = gripper.pad_depth(0.08)[0]
    local = np.array([[0.0, 0.0, depth], [0.03, 0.0, depth], [0.0, 0.1, depth], [0.0, 0.0, depth + 0.2]])
    inside = gripper.in_pad_sweep(T, 0.08, local @ T[:3, :3].T + T[:3, 3])
    np.testing.assert_allclose(inside, local[:2], atol=1e-12)  # beside the pads and past the tips: not there
    assert len(gripper.in_pad_sweep(T, 0.02, local @ T[:3, :3].T + T[:3, 3])) == 1  # 3 cm off: outside 2 cm
    fixed = selgrasp.GripperModel.from_mesh(trimesh.creation.box((0.02, 0.02, 0.02)), max_width=0.05)
    assert fixed.in_pad_sweep(T, 0.05, local).shape == (0, 3)
    with pytest.raises(ValueError, match="pose, points"):
        gripper.in_pad_sweep(T[:3], 0.08, local)
