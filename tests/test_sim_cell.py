"""The MuJoCo printer cell: objects settle on the bed; renders are exact; the D435 noise model."""

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")

import trimesh  # noqa: E402

from selgrasp.sim.camera import DepthNoise, Intrinsics, d435_noise, look_at, render  # noqa: E402
from selgrasp.sim.cell import (  # noqa: E402
    NOSLIP_ITERATIONS,
    build_cell,
    in_hand_motion,
    object_in_hand,
    object_poses,
    set_gripper_pose,
    settle,
)
from selgrasp.sim.objects import OBJECTS, convex_parts, object_mass, object_mesh  # noqa: E402


@pytest.fixture(scope="module")
def settled():
    cell = build_cell(("vase", "part1", "nozzle"), seed=3)
    assert settle(cell)
    return cell


def test_every_object_ships_its_convex_parts_and_a_pla_mass():
    for name in OBJECTS:
        parts = convex_parts(name)
        mesh = object_mesh(name)
        assert 1 <= len(parts) <= 32
        vertices = np.concatenate(parts)
        assert np.all(vertices >= mesh.bounds[0] - 2e-3) and np.all(vertices <= mesh.bounds[1] + 2e-3)
        assert 0.01 < object_mass(name) < 0.3  # kg: 40 % of solid PLA


@pytest.mark.parametrize("name", OBJECTS)
def test_each_object_settles_on_the_bed_and_stays(name):
    cell = build_cell([name], seed=OBJECTS.index(name))
    assert settle(cell)
    before = object_poses(cell)
    for _ in range(250):  # 0.5 s more
        mujoco.mj_step(cell.model, cell.data)
    after = object_poses(cell)
    assert np.abs(after[:, :3, 3] - before[:, :3, 3]).max() < 1e-3  # at rest, not drifting
    v = object_mesh(name).vertices @ after[0, :3, :3].T + after[0, :3, 3]
    assert abs(v[:, 2].min() - cell.printer.bed_top) < 3e-3  # resting on the plate, not sunk into it
    assert np.all(np.abs(cell.data.xipos[cell.object_bodies[0], :2]) < cell.printer.bed_side / 2)  # over it


SMALL = Intrinsics(width=320, height=240, fx=300, fy=310, cx=150, cy=130)


@pytest.mark.parametrize("intrinsics", [Intrinsics(), SMALL])
def test_a_noiseless_render_back_projects_onto_the_surfaces(settled, intrinsics):
    T = look_at([-0.45, 0.05, 0.35], [0.0, 0.0, 0.08])
    rgbd = render(settled, T, intrinsics)
    assert rgbd.rgb.shape == (intrinsics.height, intrinsics.width, 3) and rgbd.depth.shape == rgbd.rgb.shape[:2]
    v, u = np.nonzero(rgbd.depth > 0)
    z = rgbd.depth[v, u].astype(np.float64)
    K = intrinsics.K
    p_camera = np.column_stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z])
    p_world = p_camera @ T[:3, :3].T + T[:3, 3]
    seg = rgbd.segmentation[v, u]
    seen = 0
    for k, (name, T_obj) in enumerate(zip(settled.objects, object_poses(settled), strict=True)):
        pts = p_world[seg == k]
        if len(pts) < 20:
            continue
        seen += 1
        _, distance, _ = trimesh.proximity.closest_point(object_mesh(name), (pts[::7] - T_obj[:3, 3]) @ T_obj[:3, :3])
        assert distance.max() < 1e-3, name
    assert seen >= 3
    bed = (seg == -1) & (np.abs(p_world[:, 0]) < 0.1) & (np.abs(p_world[:, 1]) < 0.1) & (p_world[:, 2] > 0.03)
    np.testing.assert_allclose(p_world[bed, 2], settled.printer.bed_top, atol=1e-3)


def test_d435_noise_model():
    rng = np.random.default_rng(0)
    depth = np.full((200, 200), 0.5, np.float32)
    depth[:, 100:] = 0.8  # a 30 cm jump: occlusion edge
    noisy = d435_noise(depth, 616.4, rng)
    assert np.all(noisy[:, [99, 100]] == 0)  # invalid at the edge
    left = noisy[:, :98]
    assert np.allclose(left * 1000, np.round(left * 1000))  # 1 mm steps
    expected_rms = 0.5**2 * 0.08 / (616.4 * 0.050)
    assert abs(np.std(noisy[:, 102:] - 0.8) - 0.8**2 * 0.08 / (616.4 * 0.05)) < 0.4e-3
    assert np.std(left - 0.5) < expected_rms + 0.3e-3 and np.abs(np.mean(left - 0.5)) < 2e-4


def test_flying_pixels_holes_and_ripple():
    depth = np.full((200, 200), 0.5, np.float32)
    depth[:, 100:] = 0.8  # a 30 cm jump: occlusion edge
    quiet = d435_noise(depth, 616.4, np.random.default_rng(1))
    np.testing.assert_array_equal(d435_noise(depth, 616.4, np.random.default_rng(1), DepthNoise()), quiet)
    fly = d435_noise(depth, 616.4, np.random.default_rng(1), DepthNoise(edge="fly", edge_width=2))
    edge = fly[:, 97:103]
    assert np.all(edge > 0.49) and np.all(edge < 0.81)  # valid, between the two surfaces
    assert np.mean((edge > 0.52) & (edge < 0.78)) > 0.5  # mostly neither: flying
    np.testing.assert_array_equal(fly[:, :96], quiet[:, :96])  # away from the edge: untouched
    holes = d435_noise(depth, 616.4, np.random.default_rng(2), DepthNoise(holes=0.05, hole_radius=3.0))
    lost = np.mean(holes[:, 110:] == 0)
    assert 0.03 < lost < 0.08  # about the share asked for (blobs overlap a little)
    flat = np.full((200, 200), 1.0, np.float32)
    rippled = d435_noise(flat, 616.4, np.random.default_rng(3), DepthNoise(ripple=0.004, ripple_length=8.0))
    plain = d435_noise(flat, 616.4, np.random.default_rng(3))
    assert 0.003 < np.std(rippled - plain) < 0.005  # 4 mm at 1 m
    smooth = rippled - plain
    assert np.corrcoef(smooth[:, :-4].ravel(), smooth[:, 4:].ravel())[0, 1] > 0.7  # correlated over pixels
    for bad in (dict(edge="blur"), dict(holes=1.0), dict(edge_width=0), dict(ripple=-0.001)):
        with pytest.raises(ValueError):
            DepthNoise(**bad)
    draws = [DepthNoise.random(np.random.default_rng(k)) for k in range(40)]
    assert {d.edge for d in draws} == {"drop", "fly"} and max(d.holes for d in draws) <= 0.03


def test_the_simulated_ur5_is_the_pipelines_kinematics():
    import selgrasp
    from selgrasp.robot import ur5
    from selgrasp.robot.mount import HandEyeMount
    from selgrasp.sim.cell import default_robot_base

    cell = build_cell(["vase"], arm_gripper=selgrasp.load_gripper())
    m, d = cell.model, cell.data
    q = np.array([0.3, -1.2, 1.4, -0.8, 1.1, 0.4])
    for k in range(6):
        d.qpos[m.joint(f"ur5_q{k + 1}").qposadr[0]] = q[k]
    mujoco.mj_forward(m, d)
    T_world_flange = default_robot_base() @ np.asarray(ur5.fk(q), np.float64)
    mount = HandEyeMount()
    for body, T_flange_x in (("gripper", mount.T_flange_gripper), ("camera_mount", mount.T_flange_camera)):
        b = m.body(body).id
        np.testing.assert_allclose(d.xmat[b].reshape(3, 3), (T_world_flange @ T_flange_x)[:3, :3], atol=1e-6)
        np.testing.assert_allclose(d.xpos[b], (T_world_flange @ T_flange_x)[:3, 3], atol=1e-6)


def test_the_arms_joint_limits_are_in_radians_and_it_does_not_touch_itself():
    import selgrasp
    from selgrasp.robot import ur5

    cell = build_cell(["vase"], arm_gripper=selgrasp.load_gripper())
    m, d = cell.model, cell.data
    ids = [m.joint(f"ur5_q{k}").id for k in range(1, 7)]
    np.testing.assert_allclose(m.jnt_range[ids], ur5.JOINT_LIMITS)  # MjSpec defaults to degrees
    arm = [m.body(f"ur5_link{k}").id for k in range(1, 7)] + [m.body("ur5_base").id]
    for q in ([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0], [-0.9, -1.9, 2.7, -3.3, -0.8, -0.5]):
        for k, joint in enumerate(ids):
            d.qpos[m.jnt_qposadr[joint]] = q[k]
        mujoco.mj_forward(m, d)
        bodies = {(m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]) for c in d.contact[: d.ncon]}
        assert not any(a in arm and b in arm for a, b in bodies)


def test_the_object_in_the_hand_and_how_far_it_moved():
    from scipy.spatial.transform import Rotation

    import selgrasp

    cell = build_cell(["vase"], free_gripper=selgrasp.load_gripper())
    T_hand = np.eye(4)
    T_hand[:3, :3], T_hand[:3, 3] = Rotation.from_rotvec([0.4, -0.2, 1.0]).as_matrix(), [0.05, 0.1, 0.3]
    set_gripper_pose(cell, T_hand)
    mujoco.mj_forward(cell.model, cell.data)
    np.testing.assert_allclose(object_in_hand(cell), np.linalg.inv(T_hand) @ object_poses(cell)[0], atol=1e-9)
    before, after = T_hand, T_hand.copy()  # turned 20 deg, shifted 5 cm
    after[:3, :3] = Rotation.from_rotvec(np.radians(20) * np.array([0.6, 0.0, 0.8])).as_matrix() @ before[:3, :3]
    after[:3, 3] += [0.03, 0.04, 0.0]
    np.testing.assert_allclose(in_hand_motion(before, after), (0.05, np.radians(20)), atol=1e-9)


def test_only_the_arm_cell_runs_the_noslip_solver():
    import selgrasp

    assert build_cell(["vase"], arm_gripper=selgrasp.load_gripper()).model.opt.noslip_iterations == NOSLIP_ITERATIONS
    assert build_cell(["vase"], free_gripper=selgrasp.load_gripper()).model.opt.noslip_iterations == 0


def test_the_one_quaternion_helper_is_mujocos_bit_for_bit():
    """``transforms.quaternion_wxyz`` (NumPy, batched) gives ``mju_mat2Quat``'s numbers: random rotations,
    their float32 roundings (normalised) and the half turns of each branch."""
    from scipy.spatial.transform import Rotation

    from selgrasp.transforms import quaternion_wxyz

    rotations = Rotation.random(2000, random_state=4).as_matrix()
    rotations = np.concatenate([rotations, rotations.astype(np.float32).astype(np.float64),
                                np.stack([np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]),
                                          np.diag([-1.0, -1, 1])])])
    want = np.zeros((len(rotations), 4))
    for R, q in zip(rotations, want, strict=True):
        mujoco.mju_mat2Quat(q, R.reshape(-1))
    got = quaternion_wxyz(rotations.reshape(-1, 2, 3, 3)).reshape(-1, 4)  # any leading shape
    np.testing.assert_array_equal(got, want)
    assert len(np.unique(np.argmax(np.abs(want), axis=1))) == 4  # every branch taken
