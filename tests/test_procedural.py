"""Procedural training objects: every kind builds, sizes follow the range, parts are convex and the cell
drops and settles them; grasp data shards have the documented shapes and labels."""

import numpy as np
import pytest
import trimesh

from selgrasp.sim.objects import OBJECTS, SimObject
from selgrasp.sim.procedural import KINDS, TABLE_KINDS, random_object


@pytest.mark.parametrize("kind", KINDS + TABLE_KINDS)
def test_every_kind_is_a_union_of_convex_parts_in_the_size_range(kind):
    rng = np.random.default_rng(3)
    for _ in range(3):
        obj = random_object(rng, kind, size_range=(0.03, 0.12))
        assert obj.name == kind and obj.name not in OBJECTS
        # the size is the largest side of the box as built; turned, the largest side is within sqrt(3) of it
        extent = np.ptp(obj.mesh.vertices, axis=0).max()
        assert 0.03 / np.sqrt(3) <= extent <= np.sqrt(3) * 0.12
        assert abs(obj.mesh.vertices[:, 2].min()) < 1e-9  # rests on z = 0
        for part in obj.parts:
            hull = trimesh.convex.convex_hull(part)
            assert hull.volume > 0
        assert 1e-4 < obj.mass < 1.0  # kg


def test_objects_are_reproducible_from_the_generator_state():
    a, b = random_object(np.random.default_rng(5)), random_object(np.random.default_rng(5))
    assert a.name == b.name
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="kind"):
        random_object(np.random.default_rng(0), "teapot")
    with pytest.raises(ValueError, match="size_range"):
        random_object(np.random.default_rng(0), size_range=(0.1, 0.05))
    with pytest.raises(ValueError, match="mass"):
        SimObject("x", trimesh.creation.box(), (np.eye(4, 3),), 0.0)


def test_a_procedural_object_settles_on_the_bed():
    pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")
    from selgrasp.sim.cell import build_cell, object_poses, settle

    obj = random_object(np.random.default_rng(11), "bracket")
    cell = build_cell([obj], seed=0, frame=False)
    assert settle(cell, max_seconds=6.0)
    T = object_poses(cell)[0]
    low = (obj.mesh.vertices @ T[:3, :3].T + T[:3, 3])[:, 2].min()
    assert abs(low - cell.printer.bed_top) < 0.003
    assert "post0" not in [cell.model.geom(i).name for i in range(cell.model.ngeom)]


def test_grasp_data_shard_shapes_and_labels(tmp_path):
    pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")
    import selgrasp
    from selgrasp.experiments.grasp_data import POINTS, REASONS, GraspDataConfig, make_grasp_data
    from selgrasp.kernels.plane import plane_collisions
    from selgrasp.sim.cell import PrinterConfig
    from selgrasp.sim.trials import TrialConfig

    with pytest.raises(ValueError, match="depth_noise"):
        GraspDataConfig(depth_noise="kinect")
    summary = make_grasp_data(tmp_path, 1, seed=4, config=GraspDataConfig(views=2, grasps=12))
    data = np.load(tmp_path / "object_000004.npz")
    G, screened = len(data["success"]), data["screened"]
    assert summary == dict(objects=1, grasps=G, trials=int((~screened).sum()), successes=int(data["success"].sum()),
                           unseen=0)
    assert summary["trials"] == 12 and G <= 24
    assert data["points"].shape == (2, POINTS, 3) and data["T_world_camera"].shape == (2, 4, 4)
    assert data["T_world_grasp"].shape == (G, 4, 4) and data["widths"].shape == (G,)
    assert set(np.unique(data["source"])) <= {0, 1, 2} and data["reason"].max() < len(REASONS)
    assert np.array_equal(data["success"], data["reason"] == REASONS.index("held"))
    # screened grasps are those whose open hand reaches below the bed, at the grasp or at the pre-grasp
    gripper = selgrasp.load_gripper()
    bed = np.array([0.0, 0.0, 1.0, -PrinterConfig().bed_top])
    poses, widths = data["T_world_grasp"].astype(np.float64), data["widths"].astype(np.float64)
    pre = poses.copy()
    pre[:, :3, 3] -= TrialConfig().pregrasp_distance * poses[:, :3, 2]
    hull = gripper.hull_vertices()
    below = [np.asarray(plane_collisions(P, widths, *hull, gripper.sdf(), bed)) for P in (poses, pre)]
    assert np.array_equal(screened, below[0] | below[1])
    assert np.all(data["reason"][screened] == REASONS.index("hit the printer"))
    # the views' points lie in front of their cameras, at 0.2-0.6 m
    assert np.all((data["points"][..., 2] > 0.2) & (data["points"][..., 2] < 0.6))
    R = data["T_world_grasp"][:, :3, :3].astype(np.float64)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)


def test_printer_grasp_data_comes_from_the_front_and_screens_what_the_arm_cannot_reach(tmp_path):
    pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")
    import selgrasp
    from selgrasp.experiments.grasp_data import FRONT_ELEVATION, REASONS, GraspDataConfig, _ArmReach, make_grasp_data
    from selgrasp.sim.cell import build_cell

    make_grasp_data(tmp_path, 1, seed=2001, config=GraspDataConfig(views=2, grasps=24, printer=True))
    data = np.load(tmp_path / "object_002001.npz")
    # cameras look in through the open front (-x), FRONT_ELEVATION degrees above level
    axes = data["T_world_camera"][:, :3, 2]
    elevation = np.degrees(np.arcsin(-axes[:, 2]))
    low, high = FRONT_ELEVATION
    assert np.all(axes[:, 0] > 0.5) and np.all((elevation > low - 1) & (elevation < high + 1))
    # what was labelled unreachable is so by the arm's check, what was tried is reachable, and some held
    reach = _ArmReach(build_cell(["vase"], seed=0), selgrasp.load_gripper())
    unreachable = data["reason"] == REASONS.index("unreachable")
    assert unreachable.any() and data["screened"][unreachable].all() and data["success"].any()
    assert not reach(data["T_world_grasp"][unreachable].astype(np.float64)).any()
    assert reach(data["T_world_grasp"][~data["screened"]].astype(np.float64)).all()
    # a grasp straight down from above the gantry cannot be reached through the front
    top_down = np.eye(4)
    top_down[:3, :3] = np.diag([1.0, -1.0, -1.0])
    top_down[:3, 3] = [-0.05, 0.0, 0.30]
    assert not reach(top_down[None])[0]


def test_cluttered_grasp_data_keeps_the_scene_around_the_target(tmp_path):
    pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")
    from selgrasp.experiments.grasp_data import SCENE_POINTS, GraspDataConfig, make_grasp_data
    from selgrasp.models.graspnet.model import SCENE_RADIUS
    from selgrasp.sim.cell import TABLETOP

    with pytest.raises(ValueError, match="clutter"):
        GraspDataConfig(clutter=(3, 2))
    with pytest.raises(ValueError, match="clutter"):
        GraspDataConfig(clutter=(1, 2), printer=True)
    with pytest.raises(ValueError, match="kinds"):
        GraspDataConfig(kinds=("box", "teapot"))
    config = GraspDataConfig(views=2, grasps=8, clutter=(3, 3), kinds=TABLE_KINDS)
    make_grasp_data(tmp_path, 1, seed=7, config=config)
    data = np.load(tmp_path / "object_000007.npz")
    assert int(data["clutter"]) == 3 and data["scene_points"].shape == (2, SCENE_POINTS, 3)
    assert str(data["kind"]) in TABLE_KINDS
    for v in range(2):  # around the target's points, in the same camera frame, and the table among them
        scene, target = (data[k][v].astype(np.float64) for k in ("scene_points", "points"))
        assert np.all(np.linalg.norm(scene - target.mean(axis=0), axis=1) < SCENE_RADIUS + 0.02)  # a subset's mean
        T = data["T_world_camera"][v].astype(np.float64)
        height = scene @ T[:3, :3].T[:, 2] + T[2, 3]  # world z
        assert np.mean(np.abs(height - TABLETOP.bed_top) < 0.004) > 0.2
    distance = np.linalg.norm(data["T_world_camera"][:, :3, 3] - data["T_world_object"][:3, 3], axis=1)
    assert np.all((distance > 0.3) & (distance < 1.1))


def test_an_object_no_camera_sees_is_noted_not_fatal(tmp_path, monkeypatch):
    from selgrasp.experiments import grasp_data

    def hidden(seed, config=None):
        raise grasp_data.Unseen(f"seed {seed}: the object was seen from none of 12 camera poses")

    monkeypatch.setattr(grasp_data, "make_object_data", hidden)
    summary = grasp_data.make_grasp_data(tmp_path, 2, seed=30)
    assert summary["objects"] == 0 and summary["unseen"] == 2
    assert "seen from none" in (tmp_path / "object_000031.unseen").read_text()
    monkeypatch.setattr(grasp_data, "make_object_data", lambda *a: pytest.fail("a noted seed was drawn again"))
    assert grasp_data.make_grasp_data(tmp_path, 2, seed=30)["unseen"] == 2  # resumed: nothing left to do


def test_grasp_data_in_a_tote_sees_and_meets_its_walls(tmp_path):
    """--bin: the target and its neighbours settle inside the tote's walls, the views look over them and the
    scene points around the target hold the walls."""
    pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")
    from selgrasp.experiments.grasp_data import GraspDataConfig, make_grasp_data
    from selgrasp.sim.cell import TOTE, build_cell, object_poses, settle

    with pytest.raises(ValueError, match="one of printer, bin and shelf"):
        GraspDataConfig(bin=True, printer=True)
    cell = build_cell(["vase", "gearbox", "nozzle"], TOTE, seed=3, frame=False)
    settle(cell)
    inner = TOTE.bed_side / 2
    assert np.all(np.abs(object_poses(cell)[:, :2, 3]) < inner)
    names = {cell.model.geom(i).name for i in range(cell.model.ngeom)}
    assert {"bin_front", "bin_back", "bin_left", "bin_right"} <= names
    make_grasp_data(tmp_path, 1, seed=11, config=GraspDataConfig(views=2, grasps=8, clutter=(2, 2), bin=True))
    data = np.load(tmp_path / "object_000011.npz")
    assert bool(data["bin"]) and int(data["clutter"]) == 2
    for v in range(2):
        T = data["T_world_camera"][v].astype(np.float64)
        scene = data["scene_points"][v].astype(np.float64) @ T[:3, :3].T + T[:3, 3]  # world
        on_walls = (np.abs(np.abs(scene[:, :2]).max(axis=1) - inner) < 0.01) & (scene[:, 2] > TOTE.bed_top + 0.01)
        assert on_walls.any() or np.linalg.norm(data["T_world_object"][:2, 3]) < inner - 0.15  # walls in reach
        elevation = np.degrees(np.arcsin(-T[2, 2]))  # the optical axis (+z) points down this much
        assert 45 < elevation < 90


def test_grasp_data_on_a_shelf_is_seen_and_grasped_from_its_open_front(tmp_path):
    """--shelf: the objects settle on the compartment's floor under its board, the views look in from the open
    front (-x) below the board, and the random grasps come in through the front."""
    pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")
    from selgrasp.experiments.grasp_data import GraspDataConfig, make_grasp_data
    from selgrasp.sim.cell import SHELF, build_cell, object_poses, settle

    with pytest.raises(ValueError, match="one of printer, bin and shelf"):
        GraspDataConfig(shelf=True, bin=True)
    cell = build_cell(["vase", "gearbox"], SHELF, seed=3, frame=False)
    settle(cell)
    board = cell.model.geom("shelf_board")
    assert abs(cell.data.geom_xpos[board.id][2] - board.size[2] - (SHELF.bed_top + SHELF.shelf_height)) < 1e-6
    assert np.all(np.abs(object_poses(cell)[:, :2, 3]) < SHELF.bed_side / 2)
    assert "shelf_front" not in {cell.model.geom(i).name for i in range(cell.model.ngeom)}  # open at the front
    make_grasp_data(tmp_path, 1, seed=12, config=GraspDataConfig(views=2, grasps=12, clutter=(1, 1), shelf=True))
    data = np.load(tmp_path / "object_000012.npz")
    assert bool(data["shelf"]) and not bool(data["bin"]) and int(data["clutter"]) == 1
    for T in data["T_world_camera"].astype(np.float64):
        assert T[0, 3] < data["T_world_object"][0, 3]  # in front of the object (-x)
        assert T[2, 3] < SHELF.bed_top + SHELF.shelf_height  # under the board
    random = data["T_world_grasp"][data["source"] == 2]
    assert len(random) and (random[:, 0, 2] > 0).all()  # approaching towards +x: in through the front
