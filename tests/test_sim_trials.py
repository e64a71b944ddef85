"""Free-floating grasp trials: a centred grasp holds, one 2 cm off misses, trials are reproducible."""

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")

import mujoco  # noqa: E402

import selgrasp  # noqa: E402
from selgrasp.sim.cell import build_cell, object_poses, place_object, set_gripper_pose, settle  # noqa: E402
from selgrasp.sim.gripper import set_finger_opening  # noqa: E402
from selgrasp.sim.trials import TrialRunner, topdown_grasp  # noqa: E402


@pytest.fixture(scope="module")
def runner():
    gripper = selgrasp.load_gripper()
    cell = build_cell(["vase"], seed=1, free_gripper=gripper)
    place_object(cell, 0, (0.0, 0.0), 0.3)
    assert settle(cell)
    return TrialRunner(cell), gripper


def test_a_centred_grasp_holds_and_the_cell_is_restored(runner):
    trials, gripper = runner
    before = object_poses(trials.cell)
    T, width = topdown_grasp(trials.cell, gripper, yaw=np.pi / 2)
    result = trials.run(T, width)
    assert result.success and result.reason == "held" and result.slip < 0.01
    np.testing.assert_allclose(object_poses(trials.cell), before, atol=1e-9)


def test_a_grasp_beside_the_object_fails(runner):
    trials, gripper = runner
    T, width = topdown_grasp(trials.cell, gripper, yaw=np.pi / 2)
    T[:3, 3] += (0.02 + width / 2) * T[:3, 0]  # 2 cm past the object's edge along the closing axis
    result = trials.run(T, width)
    assert not result.success and result.reason == "nothing grasped"


def test_the_gantry_blocks_a_grasp_that_reaches_over_it(runner):
    trials, gripper = runner
    T, width = topdown_grasp(trials.cell, gripper, yaw=0.0)  # closing along x: a knuckle over the gantry
    T[:3, 3] += (-0.06, 0.0, 0.0)
    assert trials.run(T, width).reason in ("collision at pre-grasp", "hit the printer")


def test_the_open_hand_is_posed_with_its_fingers_coupled(runner):
    """Setting x and z of the fingers (set_finger_opening) puts them where the pipeline's gripper model has them,
    before any step: the pre-grasp contact check sees the fingers as deep as they will be."""
    trials, gripper = runner
    m, d = trials.cell.model, trials.cell.data
    T = np.eye(4)
    T[:3, 3] = (0.3, 0.2, 0.4)
    for width in (gripper.max_width, 0.05, 0.01):
        set_gripper_pose(trials.cell, T)
        opening = width / 2 - trials.open_x
        set_finger_opening(m, d.qpos, opening)
        mujoco.mj_forward(m, d)
        expected = (T @ gripper.finger_transforms(width)[0])[:3, 3]
        np.testing.assert_allclose(d.xpos[m.body("gripper_finger_plus").id], expected, atol=5e-4)
    trials._restore()


def test_trials_are_reproducible(runner):
    trials, gripper = runner
    T, width = topdown_grasp(trials.cell, gripper, yaw=np.pi / 2 + 0.3)
    assert trials.run(T, width) == trials.run(T, width)


@pytest.fixture(scope="module")
def lean():
    gripper = selgrasp.load_gripper()
    cell = build_cell(["gearbox"], seed=0, free_gripper=gripper, lean=True)
    place_object(cell, 0, (0.0, 0.0), 0.3)
    assert settle(cell)
    return cell, gripper


def test_the_lean_cell_keeps_the_bed_merges_parts_and_boxes_the_hand(lean):
    from selgrasp.sim.cell import LEAN_PARTS

    cell, gripper = lean
    m = cell.model
    names = {m.geom(k).name for k in range(m.ngeom)}
    assert "bed" in names and "gantry" not in names and "post0" not in names
    object_parts = [n for n in names if n.startswith("object0_part")]
    assert 1 <= len(object_parts) <= LEAN_PARTS
    hand = [k for k in range(m.ngeom) if m.geom(k).name.startswith("gripper_")]
    assert len(hand) == len(gripper.fixed_parts) + 2 * len(gripper.finger_parts)
    assert all(m.geom_type[k] == 6 for k in hand)  # mjGEOM_BOX: the 2F-140's parts are boxes
    runner = TrialRunner(cell)
    T, width = topdown_grasp(cell, gripper, yaw=np.pi / 2)
    assert runner.run(T, width).success
    T[:3, 3] += (0.02 + width / 2) * T[:3, 0]
    assert runner.run(T, width).reason == "nothing grasped"


@pytest.mark.slow
def test_mjx_trials_agree_with_cpu_mujoco(lean):
    """MJX (compiles for minutes on a CPU: run on a GPU) reproduces the CPU outcomes of a good and a bad grasp."""
    pytest.importorskip("mujoco.mjx", reason="needs mujoco-mjx")
    from selgrasp.sim.mjx_trials import MjxTrials

    cell, gripper = lean
    T, width = topdown_grasp(cell, gripper, yaw=np.pi / 2)
    off = T.copy()
    off[:3, 3] += (0.02 + width / 2) * T[:3, 0]
    cpu = [TrialRunner(cell).run(P, width) for P in (T, off)]
    mjx = MjxTrials(cell, batch=2).run(np.stack([T, off]), np.array([width, width]))
    assert [r.success for r in mjx] == [r.success for r in cpu] == [True, False]
    assert mjx[1].reason == "nothing grasped"
