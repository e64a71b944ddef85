"""``selgrasp demo``: the paper's experiment in the simulated cell, one object, one grasp (a full-cell trial).

1. build the cell with the object at a random place on the bed (seeded) and let it settle;
2. put the arm where the wrist camera looks into the printer at the object from the open front (IK, at least
   ``VIEW_CLEARANCE`` from the printer); when the pipeline (step 4) finds nothing to pick from there, it
   runs once more with ``resampled`` stage 9 candidates, then the view moves to the next of ``VIEW_OFFSETS``
   (the arm is placed there: motion between views is not simulated);
3. render RGB-D (D435 noise) and segment the object by name with the bundled Mask R-CNN
   (``segmentation="model"``, the default when the torch extra is installed; a view where it finds no such
   object counts as one with nothing to pick) or take its mask from the simulator (``"truth"``);
4. run the pipeline (``selgrasp.pipeline.run``) with the arm's joints, the bed as the collision plane and the
   printer's frame (its CAD: posts, gantry, top bars; the camera does not see them all) as known obstacles;
   ``variant`` picks the grasp as the paper's ablation does: "full" (all 13 stages), "stages1-10" (the
   best-scoring grasp that passed the score + orientation filters, no collision check), "stages1-6" (the
   best-scoring grasp, no filter, no collision check); those two have no stage 13 to pass over a grasp the
   arm cannot reach or move to in straight lines: their grasp is tried, and fails as "no IK solution" or
   "no safe path";
5. execute the pipeline's trajectory with the arm (the hand turns outside the printer, goes in level, then
   along the approach; any contact of the arm or hand with the printer fails the trial), open to the grasp's
   width at the pre-grasp, close, lift ``LIFT_HEIGHT`` (clear of the bed) and retreat out of the printer;
   success = the object is out of the front, held by both pads, touching nothing but the robot, and moved
   less than ``outcomes.MAX_SLIP`` / ``MAX_TILT`` in the hand since the fingers closed (the field's "still
   held", FACTS.md section 5). ``outcomes.DEMO_OUTCOMES`` lists the reasons.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import mujoco
import numpy as np

from ..config import CollisionConfig, GraspNetConfig, PipelineConfig, RobotConfig
from ..kernels import quintic
from ..pipeline.motion import MotionInputs, plan_motion
from ..pipeline.perception import RobotState
from ..pipeline.runner import PlanResult
from ..planner import Planner
from ..robot import ur5
from ..robot.grippers import load_gripper
from ..robot.mount import HandEyeMount
from ..robot.paths import level_out, linear_waypoints
from ..sim.arm import SERVO_KP, SERVO_KV
from ..sim.camera import look_at, render
from ..sim.cell import (
    Cell,
    build_cell,
    default_robot_base,
    frame_points,
    in_hand_motion,
    object_in_hand,
    object_poses,
    place_object,
    settle,
)
from ..sim.objects import object_mesh
from ..sim.outcomes import Outcome, verdict
from ..transforms import invert_rigid, transform_points
from ..types import Observation

VARIANTS = ("full", "stages1-10", "stages1-6")
SEGMENTATIONS = ("model", "truth")
# Camera positions tried, relative to the object (world frame, m), until the arm reaches one clear of the
# printer: in front of it, below the gantry, looking down at 27 deg, then 20 deg, then from either side.
VIEW_OFFSETS = np.array([[-0.40, 0.0, 0.20], [-0.45, 0.0, 0.16], [-0.40, 0.08, 0.20], [-0.40, -0.08, 0.20]])
# The camera sits 7.5 cm off the gripper's axis (robot.mount); upright, the hand would be above it, at the
# gantry's height: the view is taken with the camera turned about its optical axis, the hand below it.
UPSIDE_DOWN = np.diag([-1.0, -1.0, 1.0, 1.0])
ENTRY_DISTANCE = 0.15  # m: the hand turns to the grasp's orientation this far out from the pre-grasp
# (horizontally, towards the open front), goes in level under the gantry, then along the approach
LIFT_HEIGHT = 0.02  # m: clear of the bed, then out through the open front (5 cm put the wrist of most grasps
# into the gantry, 0.25 m above the bed)
RETREAT_DISTANCES = (0.35, 0.30, 0.25)  # m, horizontally back along the approach: the longest with a straight
# path (near the robot's base the arm folds up: 0.35 m left a few reaches short of it)
LEAD = SERVO_KV / SERVO_KP  # s: velocity feed-forward of the joint servos
HAND_MARGIN = 0.002  # m: stage 11's clearance (the servoed hand strays a few mm from its trajectory)
LINK_HEIGHT = 0.08  # m: the arm's joints stay this high above the table (links up to 0.06 m in radius)
RESAMPLE = 2  # x stage 9's candidates on a view's second try (17 scenes where 1 000 learned candidates left
# nothing to pick: 9 held with a second try of 2 000)
VIEW_CLEARANCE = 0.02  # m, between the robot at the viewing pose and the printer (the arm sags when servoed)
HOME = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])  # rad: the arm's joints at the start


class NoViewingPose(RuntimeError):
    """The arm cannot put the camera at any of ``VIEW_OFFSETS`` clear of the printer."""


@dataclasses.dataclass
class DemoResult:
    object: str
    variant: str
    success: bool
    reason: str
    chosen: int | None
    plan: PlanResult | None  # None when the segmenter found the object in no view
    observation: Observation
    frames: list  # (name, RGB image) of the execution seen from the side
    segmentation: str = "truth"
    segmentation_ms: float = 0.0  # the segmenter's time on the last view
    planning_s: float = 0.0  # segmentation and pipeline over every view tried (wall time, s)
    views: int = 0  # views the pipeline ran on


def _set_arm(cell: Cell, q: np.ndarray) -> None:
    m, d = cell.model, cell.data
    for k in range(6):
        d.qpos[m.joint(f"ur5_q{k + 1}").qposadr[0]] = q[k]
        d.ctrl[m.actuator(f"ur5_q{k + 1}").id] = q[k]
    mujoco.mj_forward(m, d)


def resampled(config: PipelineConfig) -> PipelineConfig:
    """``config`` with the next seed and ``RESAMPLE`` x stage 9's candidates (either generator): the demo's
    second try on a view where nothing could be picked."""
    return dataclasses.replace(
        config, seed=config.seed + 1,
        generator=dataclasses.replace(config.generator, num_candidates=RESAMPLE * config.generator.num_candidates),
        graspnet=dataclasses.replace(config.graspnet, num_candidates=RESAMPLE * config.graspnet.num_candidates))


def _ranking(plan: PlanResult, variant: str) -> np.ndarray:
    """The variant's candidates, best first: the pipeline's ranking ("full"), or every grasp that passed
    stage 10 ("stages1-10") or was generated ("stages1-6"), by the generator's ranking key, reachable or not."""
    if variant == "full":
        return plan.ranking
    candidates = np.flatnonzero(plan.stage_masks["orientation" if variant == "stages1-10" else "generated"])
    return candidates[np.lexsort((-plan.grasps.ranking_key()[candidates], plan.grasps.tiers()[candidates]))]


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

    def touching(self, a, b) -> bool:
        d = self.cell.data
        return any((c.geom1 in a and c.geom2 in b) or (c.geom1 in b and c.geom2 in a) for c in d.contact[: d.ncon])

    def clear_of_printer(self, margin: float) -> bool:
        """True when every arm and hand geom is at least ``margin`` m from every printer geom."""
        m, d = self.cell.model, self.cell.data
        return all(mujoco.mj_geomDistance(m, d, int(a), int(b), margin, None) >= margin
                   for a in self.robot_geoms for b in self.printer_geoms)

    def follow(self, trajectory: quintic.Trajectory, t_from: float, t_to: float, watch: bool) -> bool:
        """Servo the arm along the trajectory from ``t_from`` to ``t_to`` s (then 0.3 s to settle); False when
        (watched) the robot touched the printer."""
        m, d = self.cell.model, self.cell.data
        start = d.time
        for k in range(int(np.ceil((t_to - t_from) / m.opt.timestep)) + 150):
            t = min(t_from + d.time - start, t_to)
            q, qd = ([np.interp(t, trajectory.t, x[:, j]) for j in range(6)] for x in (trajectory.q, trajectory.qd))
            d.ctrl[self.arm_actuators] = np.add(q, LEAD * np.asarray(qd))  # the servo's damping would lag
            mujoco.mj_step(m, d)
            if watch and k % 10 == 0 and self.touching(self.robot_geoms, self.printer_geoms):
                return False
        return True

    def wait(self, seconds: float) -> None:
        for _ in range(int(round(seconds / self.cell.model.opt.timestep))):
            mujoco.mj_step(self.cell.model, self.cell.data)


def default_segmentation() -> str:
    """"model" when the torch extra and the bundled segmenter weights are installed, else "truth"."""
    import importlib.util

    if importlib.util.find_spec("torch") is None or importlib.util.find_spec("torchvision") is None:
        return "truth"
    from ..models.segmentation.maskrcnn import bundled_weights

    return "model" if bundled_weights().is_file() else "truth"


class _ObjectMask:
    """The object's mask in a render: the simulator's ("truth") or the bundled segmenter's instance of the
    object's class ("model"; None when it finds none, or several)."""

    def __init__(self, name: str, segmentation: str):
        if segmentation not in SEGMENTATIONS:
            raise ValueError(f"segmentation: expected one of {list(SEGMENTATIONS)}, got {segmentation!r}")
        self.name, self.segmentation, self.ms = name, segmentation, 0.0
        if segmentation == "model":
            import torch

            from ..models.segmentation import maskrcnn

            self.segmenter = maskrcnn.MaskRCNNSegmenter(maskrcnn.load_weights(),
                                                        device="cuda" if torch.cuda.is_available() else "cpu")

    def __call__(self, rgbd) -> np.ndarray | None:
        if self.segmentation == "truth":
            return rgbd.segmentation == 0
        start = time.perf_counter()
        try:
            return self.segmenter.find(rgbd.rgb, self.name)
        except ValueError:
            return None
        finally:
            self.ms = 1000 * (time.perf_counter() - start)


def viewing_poses(centre: np.ndarray, T_world_base: np.ndarray, mount: HandEyeMount):
    """``(T_world_camera (4, 4), q_view (6,) rad)`` for each of ``VIEW_OFFSETS`` around ``centre`` (world
    frame, m) that the arm reaches (IK nearest ``HOME``), in order; whether the arm is clear of the printer
    there is the caller's to check."""
    for offset in VIEW_OFFSETS:
        T_world_camera = look_at(centre + offset, centre) @ UPSIDE_DOWN
        T_base_flange = invert_rigid(T_world_base) @ T_world_camera @ invert_rigid(mount.T_flange_camera)
        q_all, ok = ur5.ik(T_base_flange, q_near=HOME)
        q_view, found, _ = map(np.asarray, ur5.closest(q_all, ok, HOME))
        if found:
            yield T_world_camera, q_view.astype(np.float64)


def bed_in_base(cell: Cell, T_world_base: np.ndarray) -> tuple[float, float, float, float]:
    """The printer bed's top as a plane (a, b, c, d), free space a x + b y + c z + d > 0, in the robot base's
    frame (the base upright at ``T_world_base``), metres."""
    return 0.0, 0.0, 1.0, -cell.printer.bed_top + float(T_world_base[2, 3])


def cell_config(generator: str, bed_plane) -> PipelineConfig:
    """The printer cell's ``PipelineConfig``: stage 9's ``generator`` with the learned generator's printer
    weights (its own fine-tune, ``weights.BUNDLED``), the bed's plane ``(a, b, c, d)`` in the robot base frame
    (m; ``bed_in_base``), the hand's margin and the arm's lift, entry and link clearance inside the printer."""
    return PipelineConfig(
        grasp_generator=generator, graspnet=GraspNetConfig(weights="printer"),
        collision=CollisionConfig(plane=tuple(bed_plane), plane_frame="base", margin=HAND_MARGIN),
        robot=RobotConfig(lift_height=LIFT_HEIGHT, entry_distance=ENTRY_DISTANCE, min_link_height=LINK_HEIGHT))


def run_demo(name: str = "bar_clamp", seed: int = 0, variant: str = "full", config: PipelineConfig | None = None,
             progress=None, generator: str = "graspnet", segmentation: str | None = None,
             pose: tuple[float, float, float] | None = None, execute: bool = True,
             overrides: dict | None = None) -> DemoResult:
    """The whole experiment for one object (see the module docstring); ``config`` defaults to the
    pipeline's with the printer bed as the collision plane, ``HAND_MARGIN``, the robot's ``LIFT_HEIGHT``,
    ``ENTRY_DISTANCE`` and ``LINK_HEIGHT``, and stage 9's ``generator`` ("antipodal", "graspnet" or a pair);
    ``segmentation``: "model" or "truth" (default: ``default_segmentation()``); ``pose``: (x, y, yaw) of the
    object on the bed (world m, rad; ``cell.place_object``) instead of the seed's random one (the seed still
    draws the camera noise); ``execute``: False stops once a grasp and its path are planned (reason
    "planned"; timing studies); ``overrides``: a ``PipelineConfig.from_dict`` mapping over that config (say
    ``{"generator": {"max_approach_spread": 3.14}}``)."""
    if variant not in VARIANTS:
        raise ValueError(f"variant: expected one of {list(VARIANTS)}, got {variant!r}")
    object_mask = _ObjectMask(name, segmentation or default_segmentation())
    gripper, mount, T_world_base = load_gripper(), HandEyeMount(), default_robot_base()
    cell = build_cell([name], seed=seed, arm_gripper=gripper, T_world_base=T_world_base, mount=mount)
    _set_arm(cell, HOME)
    if pose is not None:
        place_object(cell, 0, pose[:2], pose[2])
    settle(cell)
    T_obj = object_poses(cell)[0]
    vertices = object_mesh(name).vertices @ T_obj[:3, :3].T + T_obj[:3, 3]
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    executor = _Executor(cell)
    config = config or cell_config(generator, bed_in_base(cell, T_world_base))
    config = PipelineConfig.from_dict(overrides or {}, config)
    fixtures = transform_points(invert_rigid(T_world_base), frame_points(cell))  # the printer's CAD, base frame
    planner = Planner(config, warm=False)  # a trial plans a view or two: warming up would cost more
    frames, rng, plan, observation = [], np.random.default_rng(seed), None, None
    planning, views = 0.0, 0  # s of segmentation and pipeline; views the pipeline ran on
    for T_world_camera, q_view in viewing_poses(centre, T_world_base, mount):  # the next when nothing is picked
        _set_arm(cell, q_view)
        if not executor.clear_of_printer(VIEW_CLEARANCE):
            continue
        rgbd = render(cell, T_world_camera, noise=True, rng=rng)
        start = time.perf_counter()
        mask = object_mask(rgbd)
        if mask is None:  # kept for the report when no view shows the object
            observation = observation or Observation(rgbd.rgb, rgbd.depth, rgbd.K.astype(np.float32),
                                                     np.zeros(rgbd.depth.shape, bool))
            planning += time.perf_counter() - start
            continue
        observation = Observation(rgbd.rgb, rgbd.depth, rgbd.K.astype(np.float32), mask)
        for attempt in (config, resampled(config)):  # a second, larger sample when nothing could be picked
            plan = planner.plan(observation, RobotState(joints=q_view), config=attempt, progress=progress,
                                known_obstacles=fixtures)
            ranking = _ranking(plan, variant)
            if picked := len(ranking) and (variant != "full" or plan.chosen is not None):
                break
        planning, views = planning + time.perf_counter() - start, views + 1
        if picked:
            break
    result = functools.partial(DemoResult, name, variant, segmentation=object_mask.segmentation,
                               segmentation_ms=object_mask.ms, planning_s=planning, views=views)
    if observation is None:
        raise NoViewingPose(f"no viewing pose for {name} (seed {seed}) is reachable clear of the printer")
    if plan is None:
        return result(False, Outcome.OBJECT_NOT_FOUND, None, None, observation, frames)
    if len(ranking) == 0:
        return result(False, Outcome.NO_GRASP_SURVIVED, None, plan, observation, frames)
    if variant == "full":
        chosen, trajectory, marks = plan.chosen, plan.trajectory, plan.trajectory_marks
    elif not np.isfinite(plan.ik_cost[ranking[0]]):  # the variant's grasp: the arm cannot reach it
        return result(False, Outcome.NO_IK_SOLUTION, None, plan, observation, frames)
    else:  # its path is planned as stage 13 plans one, for that grasp alone and with no collision check
        motion = MotionInputs(config, gripper, mount, None, plan.grasps.poses, plan.joints_grasp,
                              plan.T_base_camera, q_view)
        chosen, trajectory, marks, _, plan.path_rejections = plan_motion(ranking[:1], motion)
    if chosen is None:
        return result(False, Outcome.NO_SAFE_PATH, None, plan, observation, frames)
    if not execute:
        return result(False, Outcome.PLANNED, chosen, plan, observation, frames)
    reason = _execute(cell, executor, plan, chosen, trajectory, marks, centre, config, frames)
    return result(reason == Outcome.HELD, reason, chosen, plan, observation, frames)


def _execute(cell: Cell, executor: _Executor, plan: PlanResult, chosen: int, trajectory: quintic.Trajectory,
             marks: dict, centre: np.ndarray, config: PipelineConfig, frames: list) -> Outcome:
    """Step 5 of the module docstring for grasp ``chosen`` of ``plan``: follow ``trajectory`` (its ``marks``:
    the time each pose is reached, s) opening to the grasp's width at the pre-grasp, close, lift, retreat out
    of the front; the outcome. The side view of each step (around ``centre``, world m) goes to ``frames``."""
    observer = look_at(centre + np.array([-0.65, -0.25, 0.30]), centre)  # outside the open front
    frames.append(("before", render(cell, observer).rgb))
    open_x = -cell.model.actuator_ctrlrange[executor.close][0]

    def fail(reason: Outcome) -> Outcome:
        frames.append((reason.replace(" ", "_"), render(cell, observer).rgb))
        return reason

    if not executor.follow(trajectory, 0.0, marks["pregrasp"], watch=True):
        return fail(Outcome.ROBOT_HIT_THE_PRINTER)
    width = float(plan.grasps.widths[chosen])  # lined up: open to it (the 2F-140's pads move as they close)
    cell.data.ctrl[executor.close] = float(np.clip(width / 2 - open_x, -open_x, 0.0))
    executor.wait(0.3)
    if not executor.follow(trajectory, marks["pregrasp"], marks["grasp"], watch=True):
        return fail(Outcome.ROBOT_HIT_THE_PRINTER)
    frames.append(("grasp", render(cell, observer).rgb))
    cell.data.ctrl[executor.close] = -open_x
    executor.wait(0.6)
    in_hand = object_in_hand(cell)
    if not executor.follow(trajectory, marks["grasp"], marks["lift"], watch=True):
        return fail(Outcome.ROBOT_HIT_THE_PRINTER)
    frames.append(("lifted", render(cell, observer).rgb))
    T_lifted = np.asarray(ur5.fk(trajectory.q[-1]), np.float64)
    out = level_out((plan.T_base_camera @ plan.grasps.poses[chosen])[:3, 2])  # out of the front
    for distance in RETREAT_DISTANCES:
        T_out = T_lifted.copy()
        T_out[:3, 3] += distance * out
        if (waypoints := linear_waypoints(trajectory.q[-1], T_out)) is not None:
            break
    if waypoints is None:
        return fail(Outcome.NO_RETREAT_PATH)  # held, no straight line out of the front (records before b5fd3f1
        # said "no safe path" here too; theirs have an executed grasp)
    r = config.robot
    retreat = quintic.trajectory(waypoints, r.max_velocity, r.max_acceleration, r.rate_hz)
    if not executor.follow(retreat, 0.0, float(retreat.t[-1]), watch=True):
        return fail(Outcome.ROBOT_HIT_THE_PRINTER)
    executor.wait(0.5)
    frames.append(("out", render(cell, observer).rgb))
    held = all(executor.touching([pad], executor.object_geoms) for pad in executor.pads)
    outside = float(cell.data.xipos[cell.object_bodies[0], 0]) < -cell.printer.frame[0] / 2
    carried = outside and not executor.touching(executor.object_geoms, executor.printer_geoms)
    return verdict(held, *in_hand_motion(in_hand, object_in_hand(cell)), carried)
