"""``selgrasp demo``: the paper's experiment in the simulated cell, one object, one grasp.

1. build the cell with the object at a random place on the bed (seeded) and let it settle;
2. put the arm where the wrist camera looks into the printer at the object from the open front (IK);
3. render RGB-D (D435 noise) and take the object's mask from the simulator (ground truth until a trained
   segmenter exists);
4. run the pipeline (``selgrasp.pipeline.run``) with the arm's joints; ``variant`` picks the grasp as the
   paper's ablation does: "full" (all 13 stages), "stages1-10" (score + orientation filters, no collision
   check), "stages1-6" (the best-scoring grasp, no filter, no collision check), always a reachable one;
5. execute it with the arm: quintic segments to the pre-grasp and the grasp (a contact of the arm or hand
   with the printer before the fingers close fails the trial), close, lift; success = the object is held
   by both pads and was lifted.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from ..config import CollisionConfig, PipelineConfig
from ..kernels import quintic
from ..pipeline.pipeline import PlanResult, RobotState, run
from ..robot import ur5
from ..robot.grippers import load_gripper
from ..robot.mount import HandEyeMount
from ..transforms import invert_rigid
from ..types import Observation
from .camera import look_at, render
from .cell import Cell, build_cell, default_robot_base, object_poses, settle
from .objects import object_mesh

VARIANTS = ("full", "stages1-10", "stages1-6")
# Camera positions tried, relative to the object (world frame, m), until the arm reaches one without touching
# the printer: in front of the printer, below the gantry, looking down at 15 deg, then at 27 deg.
VIEW_OFFSETS = np.array([[-0.45, 0.0, 0.12], [-0.40, 0.0, 0.20]])


@dataclasses.dataclass
class DemoResult:
    object: str
    variant: str
    success: bool
    reason: str
    chosen: int | None
    plan: PlanResult
    observation: Observation
    frames: list  # (name, RGB image) of the execution seen from the side


def _set_arm(cell: Cell, q: np.ndarray) -> None:
    m, d = cell.model, cell.data
    for k in range(6):
        d.qpos[m.joint(f"ur5_q{k + 1}").qposadr[0]] = q[k]
        d.ctrl[m.actuator(f"ur5_q{k + 1}").id] = q[k]
    mujoco.mj_forward(m, d)


def _choose(plan: PlanResult, variant: str) -> int | None:
    if variant == "full":
        return plan.chosen
    masks = plan.stage_masks
    keep = masks["orientation"] if variant == "stages1-10" else masks["generated"]
    candidates = np.flatnonzero(keep & np.isfinite(plan.ik_cost))
    return None if len(candidates) == 0 else int(candidates[np.argmax(plan.grasps.scores[candidates])])


class _Executor:
    def __init__(self, cell: Cell):
        m = cell.model
        self.cell = cell
        arm = [m.body(f"ur5_link{k}").id for k in range(1, 7)]
        hand = [m.body(n).id for n in ("gripper", "gripper_finger_plus", "gripper_finger_minus")]
        self.robot_geoms = np.flatnonzero(np.isin(m.geom_bodyid, arm + hand))
        self.printer_geoms = np.flatnonzero(m.geom_bodyid == 0)
        self.object_geoms = np.flatnonzero(m.geom_bodyid == cell.object_bodies[0])
        self.pads = [m.geom("gripper_plus_part0").id, m.geom("gripper_minus_part0").id]
        self.close = m.actuator("gripper_close").id
        self.arm_actuators = [m.actuator(f"ur5_q{k}").id for k in range(1, 7)]
        self.start = cell.data.time  # when the current trajectory began, s

    def touching(self, a, b) -> bool:
        d = self.cell.data
        return any((c.geom1 in a and c.geom2 in b) or (c.geom1 in b and c.geom2 in a) for c in d.contact[: d.ncon])

    def follow(self, trajectory: quintic.Trajectory, watch: bool) -> bool:
        """Servo the arm along the samples; False when (watched) the robot touched the printer."""
        m, d = self.cell.model, self.cell.data
        for k in range(int(np.ceil(trajectory.t[-1] / m.opt.timestep)) + 150):  # + 0.3 s to settle
            q = np.array([np.interp(d.time - self.start, trajectory.t, trajectory.q[:, j]) for j in range(6)])
            d.ctrl[self.arm_actuators] = q
            mujoco.mj_step(m, d)
            if watch and k % 10 == 0 and self.touching(self.robot_geoms, self.printer_geoms):
                return False
        self.start = d.time
        return True

    def wait(self, seconds: float) -> None:
        for _ in range(int(round(seconds / self.cell.model.opt.timestep))):
            mujoco.mj_step(self.cell.model, self.cell.data)
        self.start = self.cell.data.time


def run_demo(name: str = "vase", seed: int = 0, variant: str = "full", config: PipelineConfig | None = None,
             progress=None) -> DemoResult:
    """The whole experiment for one object (see the module docstring); ``config`` defaults to the
    pipeline's with the printer bed as the collision plane."""
    if variant not in VARIANTS:
        raise ValueError(f"variant: expected one of {list(VARIANTS)}, got {variant!r}")
    gripper, mount, T_world_base = load_gripper(), HandEyeMount(), default_robot_base()
    cell = build_cell([name], seed=seed, arm_gripper=gripper, T_world_base=T_world_base, mount=mount)
    home = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
    _set_arm(cell, home)
    settle(cell)
    T_obj = object_poses(cell)[0]
    vertices = object_mesh(name).vertices @ T_obj[:3, :3].T + T_obj[:3, 3]
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    executor = _Executor(cell)
    for offset in VIEW_OFFSETS:
        T_world_camera = look_at(centre + offset, centre)
        T_base_flange = invert_rigid(T_world_base) @ T_world_camera @ invert_rigid(mount.T_flange_camera)
        q_all, ok = ur5.ik(T_base_flange, q_near=home)
        q_view, found, _ = map(np.asarray, ur5.closest(q_all, ok, home))
        if found:
            _set_arm(cell, q_view.astype(np.float64))
            if not executor.touching(executor.robot_geoms, executor.printer_geoms):
                break
    else:
        raise RuntimeError(f"no viewing pose for {name} (seed {seed}) is reachable without touching the printer")
    q_view = q_view.astype(np.float64)
    frames = []
    rgbd = render(cell, T_world_camera, noise=True, rng=np.random.default_rng(seed))
    mask = rgbd.segmentation == 0
    observation = Observation(rgbd.rgb, rgbd.depth, rgbd.K.astype(np.float32), mask)
    bed_in_base = (0.0, 0.0, 1.0, -cell.printer.bed_top + float(T_world_base[2, 3]))
    config = config or PipelineConfig(collision=CollisionConfig(plane=bed_in_base, plane_frame="base"))
    plan = run(observation, config, RobotState(joints=q_view), progress=progress)
    chosen = _choose(plan, variant)
    if chosen is None:
        return DemoResult(name, variant, False, "no grasp survived", None, plan, observation, frames)
    executor.start = cell.data.time  # the pipeline ran: the trajectory starts now
    observer = look_at(centre + np.array([-0.65, -0.25, 0.30]), centre)  # outside the open front
    frames.append(("before", render(cell, observer).rgb))
    width = float(plan.grasps.widths[chosen])
    open_x = -cell.model.actuator_ctrlrange[executor.close][0]
    cell.data.ctrl[executor.close] = float(np.clip(width / 2 - open_x, -open_x, 0.0))
    q_pre, q_grasp, q_lift = plan.joints_grasp[chosen]
    r = config.robot
    reach = quintic.plan(np.stack([q_view, q_pre, q_grasp]), r.max_velocity, r.max_acceleration, r.rate_hz)
    if not executor.follow(reach, watch=True):
        frames.append(("collision", render(cell, observer).rgb))
        return DemoResult(name, variant, False, "robot hit the printer", chosen, plan, observation, frames)
    frames.append(("grasp", render(cell, observer).rgb))
    cell.data.ctrl[executor.close] = -open_x
    executor.wait(0.6)
    z_before = float(cell.data.xipos[cell.object_bodies[0], 2])
    lift = quintic.plan(np.stack([q_grasp, q_lift]), r.max_velocity, r.max_acceleration, r.rate_hz)
    executor.follow(lift, watch=False)
    executor.wait(0.5)
    frames.append(("lifted", render(cell, observer).rgb))
    lifted = float(cell.data.xipos[cell.object_bodies[0], 2]) - z_before
    held = all(executor.touching([pad], executor.object_geoms) for pad in executor.pads)
    success = held and lifted > 0.5 * r.lift_height
    reason = "held" if success else ("dropped" if not held else "not lifted")
    return DemoResult(name, variant, success, reason, chosen, plan, observation, frames)
