"""Stages 12-13 of ``run``: IK and arm clearance for every survivor (``reachability``), then a quintic
trajectory along straight lines to the best one that has one (``plan_motion``).

Poses are in the camera frame and joints in radians unless their names say otherwise.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from typing import NamedTuple

import numpy as np

from ..config import PipelineConfig
from ..kernels import quintic
from ..kernels.collision import check_collisions
from ..kernels.point_cloud import PointCloud
from ..robot import ur5
from ..robot.arm_clearance import ArmClearance
from ..robot.gripper import GripperModel
from ..robot.mount import HandEyeMount
from ..robot.paths import joint_waypoints, level_out, linear_waypoints
from ..transforms import invert_rigid, transform_points

MOTION_ATTEMPTS = 20  # stage 13 plans paths for at most this many survivors, best first


@dataclasses.dataclass(frozen=True)
class MotionInputs:
    """What stage 13 needs (``plan_motion``); camera frame unless named: scene, the downsampled scene and
    known obstacles, (K, 3) points or their ``PointCloud`` (None: the path is not checked), poses_camera
    (G, 4, 4), joints_grasp (G, 3, 6) rad, T_base_camera (4, 4), q_current (6,) rad; arm: the arm's links
    against the scene (None: not checked)."""

    config: PipelineConfig
    gripper: GripperModel
    mount: HandEyeMount
    scene: PointCloud | np.ndarray | None
    poses_camera: np.ndarray
    joints_grasp: np.ndarray
    T_base_camera: np.ndarray
    q_current: np.ndarray
    arm: ArmClearance | None = None


class Reach(NamedTuple):
    """``reachability``'s answer for G grasps: joints (G, 3, 6) rad at the pre-grasp, grasp and lift; cost
    (G,) the largest joint move to the pre-grasp, rad (inf where IK fails at any pose); clear (G,) bool: a
    candidate whose arm is clear of the scene (and above ``robot.min_link_height``) at every pose; arm: the
    ``ArmClearance`` it checked against."""

    joints: np.ndarray
    cost: np.ndarray
    clear: np.ndarray
    arm: ArmClearance

    def reachable(self) -> np.ndarray:
        """``(G,)`` bool: IK at every pose and the arm clear there."""
        return np.isfinite(self.cost) & self.clear


def entry_offsets(T_base_camera, poses_camera, distance: float) -> np.ndarray:
    """``(G, 3)`` m, base frame: from each grasp's pre-grasp to its entry, ``distance`` out, level and away
    from the approach (the end of stage 13's first line; stage 12 solves IK there too)."""
    return distance * level_out(np.asarray(poses_camera)[:, :3, 2] @ np.asarray(T_base_camera)[:3, :3].T)


def reachability(poses_camera, T_base_camera, q_current, mount: HandEyeMount, config: PipelineConfig,
                 scene_points, candidates) -> Reach:
    """Stages 12-13: IK at the poses stage 13's path goes through, for every grasp: the entry (when
    ``robot.entry_distance`` > 0), pre-grasp, grasp and lift. Each is solved where stage 13's straight lines
    end (``robot.paths``: joints that move continuously keep their branch): the first on the current joints'
    branch (``ur5.branch``; where that has no solution, the one nearest the current joints: stage 13 moves
    there in joint space), each next the one nearest the one before. For the ``candidates (G,)`` the arm
    there must be ``collision.arm_margin`` clear of ``scene_points`` (camera frame) and its joints above
    ``robot.min_link_height`` (when set). The planner's and the grasp labeller's one rule
    (``experiments.grasp_data``)."""
    r = config.robot
    arm = ArmClearance(transform_points(T_base_camera, scene_points), config.collision.arm_margin)
    T_base_grasp = T_base_camera @ poses_camera
    back_off = np.eye(4)
    back_off[2, 3] = -r.pregrasp_distance
    lift = np.eye(4)
    lift[2, 3] = r.lift_height
    gripper_to_flange = invert_rigid(mount.T_flange_gripper)
    targets = [T_base_grasp @ back_off @ gripper_to_flange, T_base_grasp @ gripper_to_flange,
               lift @ T_base_grasp @ gripper_to_flange]
    if r.entry_distance > 0:  # plan_motion's entry
        entry = targets[0].copy()
        entry[:, :3, 3] += entry_offsets(T_base_camera, poses_camera, r.entry_distance)
        targets.insert(0, entry)
    rows = np.arange(len(poses_camera))
    q_prev = np.broadcast_to(q_current, (len(poses_camera), 6)).astype(np.float32)
    solutions, found_all, clear = [], np.ones(len(poses_camera), bool), candidates.copy()
    for k, T in enumerate(targets):
        q_all, ok = (np.asarray(a) for a in ur5.ik(T.astype(np.float32), q_near=q_prev,
                                                    joint_limits=ur5.JOINT_LIMITS))
        q, found, _ = (np.asarray(a) for a in ur5.closest(q_all, ok, q_prev))
        if k == 0:  # the first line keeps the current branch
            b = int(ur5.branch(q_current))
            q = np.where(ok[:, b, None], q_all[rows, b], q)
        found_all &= found
        origins = np.asarray(ur5.joint_origins(q), np.float64)  # all (G,): one kernel per sample size
        if r.min_link_height is not None:
            clear &= origins[:, 2:, 2].min(axis=1) >= r.min_link_height
        clear &= found
        clear[clear] = arm.clear_at(origins[clear])  # the arm is checked at candidates' solutions only
        solutions.append(q.astype(np.float64))
        q_prev = q
    q = np.stack(solutions[-3:], axis=1)  # pre-grasp, grasp, lift
    cost = np.abs(q[:, 0] - np.asarray(q_current, np.float64)).max(axis=1)
    return Reach(q, np.where(found_all, cost, np.inf), clear, arm)


def plan_motion(ranking, motion: MotionInputs):
    """Stage 13: the first of the best ``MOTION_ATTEMPTS`` grasps of ``ranking`` (indices, best first) whose
    hand can move there and up in straight lines (``robot.paths``; the first move in joint space where its
    line would cross a singularity) without touching the scene: current joints -> entry (``robot.
    entry_distance`` m out from the pre-grasp, level, away from the approach; only when > 0) -> pre-grasp ->
    grasp -> lift; the open hand is checked against ``motion.scene`` (unless None) at
    every waypoint up to the pre-grasp, with ``collision.path_margin`` (stage 11 checked the rest), the arm's
    links (``motion.arm``, unless None) at every waypoint after the first, and the arm's joints above
    ``robot.min_link_height`` at every waypoint. Returns
    (chosen or None, Trajectory or None, marks: the time each pose is reached (s), joints (3, 6) at the
    pre-grasp, grasp and lift (rad), the trajectory's IK branch, rejections: {reason: count} of the grasps
    tried before)."""
    m = motion
    r = m.config.robot
    camera_base = invert_rigid(m.T_base_camera)
    rejections = Counter()
    for index in ranking[:MOTION_ATTEMPTS]:
        goals = dict(zip(("pregrasp", "grasp", "lift"), np.asarray(ur5.fk(m.joints_grasp[index]), np.float64),
                         strict=True))
        if r.entry_distance > 0:
            entry = goals["pregrasp"].copy()
            entry[:3, 3] += entry_offsets(m.T_base_camera, m.poses_camera[index:index + 1], r.entry_distance)[0]
            goals = {"entry": entry, **goals}
        legs, origins, q, reason = [], [], m.q_current, None
        for name, T in goals.items():
            leg = linear_waypoints(q, T)
            if leg is None and not legs:  # the first move may go around a singularity, in joint space
                leg = joint_waypoints(q, T)
            if leg is None:
                reason = f"no move to the {name} (reach or singularity)"
                break
            legs.append(leg if not legs else leg[1:])  # the previous leg's last waypoint once
            origins.append(np.asarray(ur5.joint_origins(legs[-1]), np.float64))
            if r.min_link_height is not None and origins[-1][:, 2:, 2].min() < r.min_link_height:
                reason = "arm below robot.min_link_height"  # found before the next leg's IK
                break
            q = leg[-1]
        if reason is not None:
            rejections[reason] += 1
            continue
        waypoints, origins = np.concatenate(legs), np.concatenate(origins)
        ends = dict(zip(goals, np.cumsum([len(leg) for leg in legs]) - 1, strict=True))  # last waypoint of each
        if m.arm is not None and not m.arm.clear_at(origins[1:]).all():
            rejections["arm meets the scene"] += 1
            continue
        if m.scene is not None:
            to_pregrasp = waypoints[1: ends["pregrasp"] + 1]
            hand = camera_base @ np.asarray(ur5.fk(to_pregrasp), np.float64) @ m.mount.T_flange_gripper
            c = m.config.collision
            if np.any(check_collisions(hand.astype(np.float32), m.scene, m.gripper, None, c.path_margin,
                                       c.backend)):
                rejections["hand meets the scene"] += 1
                continue
        trajectory = quintic.trajectory(waypoints, r.max_velocity, r.max_acceleration, r.rate_hz)
        marks = {name: float(trajectory.segment_ends[e - 1]) for name, e in ends.items()}
        joints = np.stack([waypoints[ends[name]] for name in ("pregrasp", "grasp", "lift")])
        return int(index), trajectory, marks, joints, dict(rejections)
    return None, None, {}, None, dict(rejections)
