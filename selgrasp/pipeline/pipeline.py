"""``run(observation, config, robot_state)``: the paper's 13 stages as one straight list.

     1  current gripper pose        RobotState: joints (fk) or the camera pose; in the camera frame the
                                    wrist-mounted gripper's pose is the mount's T_camera_gripper, always
     2  capture                     the Observation (RGB, depth in metres, K)
     3  segmentation                observation.mask (the user's, or ``models.segmentation``'s instance)
   4-5  masked back-projection      N_r: max_object_points masked pixels, occluding-contour ones first
     6  statistical outlier removal N_f, and its normals (exact ones at the occluding contour)
     7  scene cloud                 K_r: every pixel with valid depth
     8  voxel downsampling          K_d, less the wrist camera's view of its own gripper; and the support
                                    plane: collision.plane, else one estimated under the target (``support``:
                                    RANSAC on K_d, ``support.*``), else none (the result says why)
     9  grasp generation            G candidates (any GraspGenerator; default the antipodal sampler),
                                    told the support's up-normal: the support plane's, else the robot
                                    base's +z when the robot pose is known (an upright arm), else none
    10  score and orientation       score > min_score, orientation near the current gripper's, and no
                                    approach rising from the support plane (filters.max_approach_rise)
    11  collision check             no point of K_d (and of known obstacles) inside the gripper (the
                                    engine), the support plane (the hand also closed on the target's cloud:
                                    fingers that go deeper as they close must not reach it; support.clearance
                                    above an estimated one); also along the approach from the
                                    pre-grasp (collision.approach_checks), and lifted clear of the known
                                    obstacles
    12  base frame                  T_base_grasp = T_base_camera T_camera_grasp
    13  reachability, trajectory    UR5 IK for (entry,) pre-grasp, grasp and lift on the branch the path keeps,
                                    the arm's links clear of the scene cloud and known obstacles there (and
                                    above robot.min_link_height); quintic segments along straight lines
                                    to the best one that has them (the hand and the arm checked all along)

Ranking of the survivors: a lower ``Grasps.tier`` first (two generators combined: the first's), then those
whose hand, closed fully, stays above the support plane (should the target slip or be narrower than its
cloud, the fingers do not dig into the support), then higher priority (the generator's ``Grasps.priority``,
else its score), then smaller rotation angle to the current gripper orientation, then smaller IK cost (max
joint move from the current joints; only with a robot pose). Two generators combined (``models.combined``,
"antipodal+graspnet"): the first alone plans, and both only where it chose no grasp.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections import Counter
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..config import PipelineConfig
from ..kernels import quintic
from ..kernels.backproject import backproject, random_subset
from ..kernels.collision import check_collisions
from ..kernels.normals import contour_normals, estimate_normals
from ..kernels.orientation import stage10_mask
from ..kernels.outliers import statistical_inliers
from ..kernels.plane import plane_collisions
from ..kernels.sdf_grid import grid_box, gripper_distance
from ..kernels.voxel import MAX_CELLS, voxel_downsample
from ..models import generator_name, make_generator
from ..models.combined import CombinedGenerator
from ..models.protocol import GraspGenerator, scene_arguments
from ..robot import ur5
from ..robot.arm_clearance import ArmClearance
from ..robot.gripper import GripperModel
from ..robot.grippers import load_gripper
from ..robot.mount import HandEyeMount
from ..robot.paths import joint_waypoints, level_out, linear_waypoints
from ..transforms import check_rigid_poses, invert_rigid, transform_points
from ..types import Grasps, Observation
from .rejections import first_failures, generation
from .support import SupportPlane, check_plane_faces_camera, estimate_support


@dataclasses.dataclass(frozen=True)
class RobotState:
    """Where the arm is (stage 1): ``joints (6,)`` rad, or ``T_base_camera (4, 4)`` m; at most one."""

    joints: np.ndarray | None = None
    T_base_camera: np.ndarray | None = None


@dataclasses.dataclass
class PlanResult:
    """Everything ``run`` computed, in the camera frame unless named otherwise.

    grasps:         all G candidates (``Grasps``: T_camera_grasp poses, widths, scores, valid), NumPy
    stage_masks:    {stage: (G,) bool}, cumulative: "generated", "score", "orientation", "collision_free",
                    "reachable" (the last only with a robot pose: IK at (entry,) pre-grasp, grasp and lift on
                    the branch stage 13's path keeps, and the arm clear of the scene there,
                    ``robot.arm_clearance``, and above ``robot.min_link_height``)
    approach_angle, rotation_angle: (G,) rad, against the current gripper orientation
    counts:         {quantity: int}, the funnel (points and grasps per stage)
    timings_ms:     {stage: milliseconds}, each stage's wall time (its device work waited for), and
                    ``BETWEEN_STAGES``: the rest of run()'s; they sum to run()'s wall time (``FIRST_ALONE``:
                    a combined generator's first plan, where it chose nothing)
    object_points:  (N_f, 3) the cleaned object cloud; scene_points (K_d, 3) the downsampled scene (and the
                    known obstacles, when given)
    ranking:        (S,) survivor indices into grasps, best first
    chosen:         index of the chosen grasp, or None when none survives
    T_base_camera:  (4, 4) or None; joints_current (6,) or None
    joints_grasp:   (G, 3, 6) IK at pre-grasp, grasp, lift (rad), or None
    ik_cost:        (G,) max joint move to the pre-grasp (rad; inf where IK fails), or None
    trajectory:     quintic.Trajectory to the chosen grasp and up (linear moves between the poses), or None
    trajectory_marks: {"entry" (when robot.entry_distance > 0), "pregrasp", "grasp", "lift": the time (s)
                    the trajectory reaches that pose}
    path_rejections: {reason: count} of the grasps stage 13 tried and gave up on (``plan_motion``)
    support:        the support plane (``SupportPlane``: given, estimated, or none and why)
    rejections:     {stage: {reason: count}}: why each stage's rejected candidates were rejected, each counted
                    once (``pipeline.rejections``; stage 13's are ``path_rejections``)
    """

    config: PipelineConfig
    grasps: Grasps
    stage_masks: dict
    approach_angle: np.ndarray
    rotation_angle: np.ndarray
    counts: dict
    timings_ms: dict
    object_points: np.ndarray
    scene_points: np.ndarray
    ranking: np.ndarray
    chosen: int | None
    T_base_camera: np.ndarray | None = None
    joints_current: np.ndarray | None = None
    joints_grasp: np.ndarray | None = None
    ik_cost: np.ndarray | None = None
    trajectory: quintic.Trajectory | None = None
    trajectory_marks: dict = dataclasses.field(default_factory=dict)
    path_rejections: dict = dataclasses.field(default_factory=dict)
    support: SupportPlane | None = None
    rejections: dict = dataclasses.field(default_factory=dict)


BETWEEN_STAGES = "between stages"  # timings_ms: run()'s wall time that no stage's entry holds (set-up, glue)
FIRST_ALONE = "the first generator's plan (none chosen)"  # timings_ms: a lazy CombinedGenerator's first plan
MOTION_ATTEMPTS = 20  # stage 13 plans paths for at most this many survivors, best first
CLOSING_POINTS = 512  # target points the closing hand is stopped by at stage 11 (evenly spaced rows)


@dataclasses.dataclass(frozen=True)
class MotionInputs:
    """What stage 13 needs (``plan_motion``); camera frame unless named: scene_points (K, 3) the downsampled
    scene and known obstacles (None: the path is not checked), poses_camera (G, 4, 4), joints_grasp
    (G, 3, 6) rad, T_base_camera (4, 4), q_current (6,) rad; arm: the arm's links against the scene (None:
    not checked)."""

    config: PipelineConfig
    gripper: GripperModel
    mount: HandEyeMount
    scene_points: np.ndarray
    poses_camera: np.ndarray
    joints_grasp: np.ndarray
    T_base_camera: np.ndarray
    q_current: np.ndarray
    arm: ArmClearance | None = None


class _Stages:
    """Times each stage (waiting for its device work) and reports progress; ``finish`` books the rest of the
    wall time since it was made (set-up and the work between stages) as ``BETWEEN_STAGES``."""

    def __init__(self, progress: Callable[[str], None] | None):
        self.timings_ms: dict[str, float] = {}
        self.progress = progress
        self.start = time.perf_counter()

    def finish(self) -> dict[str, float]:
        self.timings_ms[BETWEEN_STAGES] = 1e3 * (time.perf_counter() - self.start) - sum(self.timings_ms.values())
        return self.timings_ms

    def __call__(self, name: str, fn, *args):
        if self.progress:
            self.progress(name)
        start = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        self.timings_ms[name] = 1e3 * (time.perf_counter() - start)
        return out


def _mount(config: PipelineConfig) -> HandEyeMount:
    r = config.robot
    kwargs = {k: np.asarray(getattr(r, k), float) for k in ("T_flange_gripper", "T_gripper_camera")
              if getattr(r, k) is not None}
    return HandEyeMount(**kwargs)


def _current_joints(state: RobotState, mount: HandEyeMount, config: PipelineConfig):
    """Stage 1: (joints (6,), T_base_camera (4, 4)), or (None, None) without a robot pose."""
    if state.joints is not None and state.T_base_camera is not None:
        raise ValueError("robot_state: give joints or T_base_camera, not both")
    if state.joints is not None:
        q = np.asarray(state.joints, dtype=np.float64)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"joints: expected 6 finite joint angles in rad, got shape {q.shape}: {q}")
        return q, np.asarray(ur5.fk(q), np.float64) @ mount.T_flange_camera
    if state.T_base_camera is not None:
        T = check_rigid_poses(np.asarray(state.T_base_camera)[None], "T_base_camera")[0]
        q_all, ok = ur5.ik(T @ invert_rigid(mount.T_flange_camera), q_near=np.asarray(config.robot.home))
        q, found, _ = ur5.closest(q_all, ok, np.asarray(config.robot.home))
        if not bool(found):
            raise ValueError("T_base_camera: the UR5 cannot place the camera there with this hand-eye mount")
        return np.asarray(q, np.float64), T
    return None, None


def _object_cloud(key, obs: Observation, config: PipelineConfig):
    """The masked points, occluding-contour pixels first (where the antipodal pairs of a single view are),
    then a uniform random subset of the rest; and the exact normals at the contour."""
    p = config.perception
    points, valid = backproject(obs.depth, obs.K, obs.mask, p.min_depth, p.max_depth)
    contour, on_contour = contour_normals(obs.mask, obs.depth, obs.K)
    points, valid, pixel = random_subset(key, points, valid, p.max_object_points, on_contour)
    return points, valid, contour[pixel], on_contour[pixel]


def _object_normals(points, inliers, contour, on_contour, config: PipelineConfig):
    """Exact normals at the occluding contour, PCA normals facing the camera elsewhere."""
    pca = estimate_normals(points, inliers, config.generator.normal_neighbours)
    return jnp.where(on_contour[:, None], contour, pca)


def object_cloud(observation: Observation, config: PipelineConfig | None = None):
    """Stages 4-6 alone, as ``run`` does them (the same key): the target's cloud as the grasp generator gets
    it. Returns ``points (N, 3)`` camera frame m (N = ``perception.max_object_points``), ``inliers (N,)`` bool
    and ``normals (N, 3)`` unit (exact at the occluding contour, PCA facing the camera elsewhere)."""
    config = config or PipelineConfig()
    _check_observation(observation)
    p = config.perception
    points, valid, contour, on_contour = _object_cloud(jax.random.split(jax.random.key(config.seed))[0],
                                                       observation, config)
    inliers = statistical_inliers(points, valid, p.nb_neighbors, p.std_ratio)
    return points, inliers, _object_normals(points, inliers, contour, on_contour, config)


def _scene_cloud(obs: Observation, config: PipelineConfig):
    p = config.perception
    return backproject(obs.depth, obs.K, None, p.min_depth, p.max_depth)


def _voxels(scene, scene_valid, config: PipelineConfig) -> np.ndarray:
    """Voxel means of the scene, compacted on the host: ``(K_d, 3)``."""
    p = config.perception
    centroids, valid, _, overflow = voxel_downsample(scene, scene_valid, p.voxel_size)
    if bool(overflow):
        raise ValueError(f"perception.voxel_size: the scene spans more than {MAX_CELLS} voxels of "
                         f"{p.voxel_size} m on an axis; lower perception.max_depth or use larger voxels")
    return np.asarray(centroids)[np.asarray(valid)]


def scene_cloud(observation: Observation, config: PipelineConfig | None = None) -> np.ndarray:
    """Stages 7-8 alone for a camera that is not on the wrist (no self-filter): the voxel-downsampled scene,
    ``(K_d, 3)`` camera frame, metres."""
    config = config or PipelineConfig()
    return _voxels(*_scene_cloud(observation, config), config)


def _downsample(scene, scene_valid, config: PipelineConfig, gripper, T_camera_gripper):
    """Voxel means of the scene (compacted, on the host), less the wrist-mounted gripper's own fingers and
    body where the camera sees them: voxels within ``perception.self_filter_margin`` of the open gripper."""
    p = config.perception
    points = _voxels(scene, scene_valid, config)
    in_gripper = (points - T_camera_gripper[:3, 3]) @ T_camera_gripper[:3, :3]  # camera -> gripper frame
    near = np.flatnonzero(np.linalg.norm(in_gripper, axis=1) < _reach(gripper.sdf()) + p.self_filter_margin)
    own = gripper_distance(np, gripper.sdf(), in_gripper[near], np.asarray(gripper.max_width), np.float32)
    return np.delete(points, near[own <= p.self_filter_margin], axis=0)


def _obstacles_in_camera(points, T_base_camera) -> np.ndarray:
    points = np.asarray(points, np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
        raise ValueError(f"known_obstacles: expected (M, 3) finite points in metres, got shape {points.shape}")
    if T_base_camera is None:
        raise ValueError("known_obstacles are in the base frame: give a robot pose (joints or T_base_camera)")
    return transform_points(invert_rigid(T_base_camera), points).astype(np.float32)


def _approach_corridor(poses, widths, checks: int, distance: float):
    """The hand where it travels to each grasp: the grasp poses and ``checks`` more, evenly spaced back along
    the approach up to ``distance`` m (the pre-grasp). Returns ``((checks + 1) G, 4, 4)`` poses, ordered by
    back-off then grasp, and their widths."""
    if checks < 0:
        raise ValueError(f"collision.approach_checks: expected >= 0, got {checks}")
    back = np.tile(np.eye(4, dtype=poses.dtype), (checks + 1, 1, 1))
    back[:, 2, 3] = -np.linspace(0.0, distance, checks + 1)
    path = np.einsum("gij,kjl->kgil", poses, back).reshape(-1, 4, 4)
    return path, np.tile(widths, checks + 1)


def _lifted(poses, T_base_camera, height: float):
    """The grasp poses moved ``height`` m straight up in the base frame (camera frame, (G, 4, 4))."""
    lifted = poses.copy()
    lifted[:, :3, 3] += height * T_base_camera[2, :3].astype(poses.dtype)  # base z in the camera frame
    return lifted


def _entry_offsets(T_base_camera, poses_camera, distance: float) -> np.ndarray:
    """``(G, 3)`` m, base frame: from each grasp's pre-grasp to its entry, ``distance`` out, level and away
    from the approach (the end of stage 13's first line; stage 12 solves IK there too)."""
    return distance * level_out(np.asarray(poses_camera)[:, :3, 2] @ np.asarray(T_base_camera)[:3, :3].T)


def _reach(sdf) -> float:
    """Distance from the gripper origin beyond which no point can be inside any of its grids, m."""
    def farthest_corner(grid):
        per_axis = np.stack(grid_box(np, grid, np.float64), axis=1)  # (3, 2): each axis's low and high
        corners = np.stack(np.meshgrid(*per_axis, indexing="ij"), -1).reshape(-1, 3)
        return np.linalg.norm(corners, axis=1).max()

    finger_shift = np.linalg.norm(np.asarray(sdf.finger_offsets), axis=1).max()
    return float(max(farthest_corner(sdf.fixed), farthest_corner(sdf.finger) + finger_shift))


def _reachability(poses_camera, T_base_camera, q_current, mount, config, scene_points, candidates):
    """Stages 12-13: IK at the poses stage 13's path goes through, for every grasp: the entry (when
    ``robot.entry_distance`` > 0), pre-grasp, grasp and lift. Each is solved where stage 13's straight lines
    end (``robot.paths``: joints that move continuously keep their branch): the first on the current joints'
    branch (``ur5.branch``; where that has no solution, the one nearest the current joints: stage 13 moves
    there in joint space), each next the one nearest the one before. For the ``candidates (G,)`` the arm
    there must be ``collision.arm_margin`` clear of ``scene_points`` (camera frame) and its joints above
    ``robot.min_link_height`` (when set). Returns (q (G, 3, 6) at the pre-grasp, grasp and lift, rad;
    cost (G,): max joint move to the pre-grasp, inf where IK fails; clear (G,): a candidate whose arm is
    clear at every pose; the ``ArmClearance``)."""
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
        entry[:, :3, 3] += _entry_offsets(T_base_camera, poses_camera, r.entry_distance)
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
    return q, np.where(found_all, cost, np.inf), clear, arm


def run(observation: Observation, config: PipelineConfig | None = None, robot_state: RobotState | None = None,
        generator: GraspGenerator | None = None, progress: Callable[[str], None] | None = None,
        known_obstacles: np.ndarray | None = None) -> PlanResult:
    """Plan a grasp of the masked object; see the module docstring for the stages and the ranking.

    observation: an ``Observation`` with the target's mask; config: default ``PipelineConfig()``;
    robot_state: joints or camera pose (without one, stages 12-13 are skipped); generator: default the one
    ``config.grasp_generator`` names (``models.generator_name``, ``make_generator``; a generator with
    ``wants_scene`` also gets the stage-8 scene cloud as ``scene_points``, and ``support_plane`` when there is a
    plane); progress: called with each stage's name as it starts;
    known_obstacles: ``(M, 3)`` points in the robot's base frame, metres, on fixtures the camera may not see
    (sampled from a CAD model of the workcell), joined to the scene cloud for stage 11 (needs a robot pose).
    """
    stage = _Stages(progress)
    config = config or PipelineConfig()
    _check_observation(observation)
    gripper = load_gripper(config.gripper)
    mount = _mount(config)
    p, f, c = config.perception, config.filters, config.collision
    key_points, key_grasps = jax.random.split(jax.random.key(config.seed))

    q_current, T_base_camera = stage("1 current gripper pose", _current_joints, robot_state or RobotState(), mount,
                                     config)
    points, valid, contour, on_contour = stage("4-5 masked back-projection", _object_cloud, key_points,
                                               observation, config)
    inliers = stage("6 outlier removal", statistical_inliers, points, valid, p.nb_neighbors, p.std_ratio)
    normals = stage("6 normals", _object_normals, points, inliers, contour, on_contour, config)
    scene, scene_valid = stage("7 scene cloud", _scene_cloud, observation, config)
    scene_points = stage("8 voxel downsampling", _downsample, scene, scene_valid, config, gripper,
                         mount.T_camera_gripper)
    object_points = np.asarray(points)[np.asarray(inliers)]  # N_f, compacted on the host
    support = stage("8 support plane", _support_plane, config, T_base_camera, scene_points,
                    object_points)  # what the camera sees, not the known obstacles
    if known_obstacles is not None:
        obstacles = _obstacles_in_camera(known_obstacles, T_base_camera)
        scene_points = np.concatenate([scene_points, obstacles])
    plane = support.plane
    plane_margin = max(c.margin, config.support.clearance) if support.source == "estimated" else c.margin
    up = _support_normal(plane, T_base_camera)
    if generator is None:  # the result's config names the generator that ran ("auto" resolved)
        known = "given" if support.source == "given" or T_base_camera is not None else (
            "estimated" if up is not None else None)  # see PipelineConfig
        config = dataclasses.replace(config, grasp_generator=generator_name(config, known))
        generator = make_generator(config, gripper)

    def plan(generator) -> PlanResult:  # stages 9-13
        # the learned generator refines against the scene (and plane)
        generator = functools.partial(generator, **scene_arguments(generator, scene_points, plane))
        grasps = stage("9 grasp generation", generator, key_grasps, points, inliers, normals, up)
        grasps = Grasps(*(None if a is None else np.asarray(a) for a in grasps))
        R_current = mount.T_camera_gripper[:3, :3]
        keep, score_ok, _, approach, rotation = (np.asarray(a) for a in stage(
            "10 score and orientation filter", stage10_mask, grasps.valid, grasps.scores, grasps.poses, R_current,
            f.min_score, f.max_approach_angle, f.max_rotation_angle))
        rise = np.zeros(len(keep)) if plane is None else grasps.poses[:, :3, 2] @ plane[:3]  # sin of the rise
        from_above = rise <= np.sin(f.max_approach_rise)
        keep = keep & from_above  # no hand comes up from under its support
        rejections = {"9 grasp generation": generation(grasps), "10 score and orientation filter": first_failures(
            grasps.valid, [(f"score <= {f.min_score:g}", score_ok),
                           (f"approach more than {np.degrees(f.max_approach_angle):.0f} deg off the gripper's",
                            approach <= f.max_approach_angle),
                           (f"rotation more than {np.degrees(f.max_rotation_angle):.0f} deg off the gripper's",
                            rotation <= f.max_rotation_angle),
                           (f"approach rising more than {np.degrees(f.max_approach_rise):.0f} deg from the support",
                            from_above)])}
        clear, closes_clear = _collision_stage(stage, grasps, keep, scene_points, object_points, gripper, config, plane,
                                               plane_margin, None if known_obstacles is None else obstacles,
                                               T_base_camera)
        rejections["11 collision check"] = first_failures(keep, list(clear.items()))
        masks = {"generated": grasps.valid, "score": score_ok, "orientation": keep}
        masks["collision_free"] = keep & np.logical_and.reduce(list(clear.values()))

        joints_grasp = ik_cost = trajectory = arm = None
        marks, path_rejections = {}, {}
        survivors = masks["collision_free"]
        if T_base_camera is not None:
            joints_grasp, ik_cost, arm_clear, arm = stage("12-13 base frame, IK and arm clearance", _reachability,
                                                          grasps.poses, T_base_camera, q_current, mount, config,
                                                          scene_points, survivors)
            rejections["12-13 IK and arm clearance"] = first_failures(survivors, [
                ("no IK (entry, pre-grasp, grasp or lift)", np.isfinite(ik_cost)),
                ("the arm meets the scene or goes below robot.min_link_height", arm_clear)])
            masks["reachable"] = survivors = survivors & np.isfinite(ik_cost) & arm_clear
        idx = np.flatnonzero(survivors)
        tiebreak = ik_cost[idx] if ik_cost is not None else np.zeros(len(idx))
        ranking = idx[np.lexsort((tiebreak, np.asarray(rotation)[idx], -grasps.ranking_key()[idx],
                                  ~closes_clear[idx], grasps.tiers()[idx]))]
        chosen = int(ranking[0]) if len(ranking) else None
        if joints_grasp is not None and len(ranking):
            motion = MotionInputs(config, gripper, mount, scene_points, grasps.poses, joints_grasp, T_base_camera,
                                  q_current, arm)
            chosen, trajectory, marks, joints, path_rejections = stage("13 quintic trajectory", plan_motion, ranking,
                                                                       motion)
            if chosen is not None:
                joints_grasp[chosen] = joints
            rejections["13 path"] = dict(path_rejections)
            if chosen is None and len(ranking) > MOTION_ATTEMPTS:
                rejections["13 path"][f"not tried (beyond the best {MOTION_ATTEMPTS})"] = len(ranking) - MOTION_ATTEMPTS

        counts = {"object_points": int(np.sum(valid)), "object_points_filtered": int(np.sum(inliers)),
                  "scene_points": int(np.sum(scene_valid)), "scene_points_downsampled": len(scene_points),
                  "candidates": len(grasps.valid)}
        counts.update({f"grasps_{name}": int(m.sum()) for name, m in masks.items()})
        return PlanResult(config, grasps, masks, np.asarray(approach), np.asarray(rotation), counts, stage.finish(),
                          object_points, scene_points, ranking, chosen, T_base_camera, q_current, joints_grasp,
                          ik_cost, trajectory, marks, path_rejections, support, rejections)

    if isinstance(generator, CombinedGenerator) and generator.lazy:  # the first alone, both where it has no plan
        perceived, started = dict(stage.timings_ms), time.perf_counter()
        alone = plan(generator.first)
        if alone.chosen is not None:
            return alone
        stage.timings_ms = {**perceived, FIRST_ALONE: 1e3 * (time.perf_counter() - started)}
        generator = generator.both(alone.grasps)  # the first's grasps again, the second's added
    return plan(generator)


def _collision_stage(stage, grasps: Grasps, keep, scene_points, object_points, gripper, config: PipelineConfig,
                     plane, plane_margin: float, obstacles,
                     T_base_camera) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Stage 11 on stage 10's survivors ``keep (G,)``: ``{reason: clear (G,) bool}`` for each test, in order
    (True where it passes or was not run; the hand closes on ``object_points``, the target's cloud), and
    ``(G,)`` bool: the hand closed fully stays above the plane too (a grasp the ranking prefers: should the
    target slip or be narrower than its cloud, the fingers do not dig into the support)."""
    c, G = config.collision, len(grasps.poses)
    kept = np.flatnonzero(keep)  # the grids check stage 10's survivors only
    every_path, every_width = _approach_corridor(grasps.poses, grasps.widths, c.approach_checks,
                                                 config.robot.pregrasp_distance)
    on_kept = (np.arange(c.approach_checks + 1)[:, None] * G + kept).ravel()  # the survivors' rows, same order
    hit = np.asarray(stage("11 collision check", check_collisions, every_path[on_kept], scene_points, gripper,
                           every_width[on_kept], c.margin, c.backend)).reshape(c.approach_checks + 1, len(kept))
    clear = {name: np.ones(G, bool) for name in ("scene points inside the hand at the grasp",
                                                  "scene points inside the hand on the approach")}
    clear["scene points inside the hand at the grasp"][kept] = ~hit[0]
    clear["scene points inside the hand on the approach"][kept] = ~hit[1:].any(axis=0)
    closes_clear = np.ones(G, bool)
    if plane is not None:  # open along the approach; at the grasp closed on the target and closed fully (the
        fixed_v, finger_v = gripper.hull_vertices()  # 2F-140's pads go deeper closing); one kernel shape
        sample = object_points[np.linspace(0, len(object_points) - 1, min(len(object_points), CLOSING_POINTS),
                                           dtype=int)]  # every candidate and few points: few compiled shapes
        closed = stage("11 the hand closed on the target", gripper.closed_widths, grasps.poses, grasps.widths, sample)
        poses_plane = np.concatenate([every_path, grasps.poses, grasps.poses])
        widths_plane = np.concatenate([every_width, closed, np.zeros_like(closed)])
        below = np.asarray(stage("11 collision check (plane)", plane_collisions, poses_plane, widths_plane, fixed_v,
                                 finger_v, gripper.sdf(), plane, plane_margin)).reshape(-1, G)
        clear["the hand below the support plane"] = ~below[:-1].any(axis=0)
        closes_clear = ~below[-1]
    if obstacles is not None:  # lifting, the object goes with the hand: only the fixtures can be hit
        clear["lifting into the known obstacles"] = np.ones(G, bool)
        clear["lifting into the known obstacles"][kept] = ~np.asarray(stage(
            "11 collision check (lift)", check_collisions, _lifted(grasps.poses[kept], T_base_camera,
                                                                   config.robot.lift_height),
            obstacles, gripper, grasps.widths[kept], c.margin, c.backend))
    return clear, closes_clear


def plan_motion(ranking, motion: MotionInputs):
    """Stage 13: the first of the best ``MOTION_ATTEMPTS`` grasps of ``ranking`` (indices, best first) whose
    hand can move there and up in straight lines (``robot.paths``; the first move in joint space where its
    line would cross a singularity) without touching the scene: current joints -> entry (``robot.
    entry_distance`` m out from the pre-grasp, level, away from the approach; only when > 0) -> pre-grasp ->
    grasp -> lift; the open hand is checked against ``motion.scene_points`` (unless None) at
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
            entry[:3, 3] += _entry_offsets(m.T_base_camera, m.poses_camera[index:index + 1], r.entry_distance)[0]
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
        if m.scene_points is not None:
            to_pregrasp = waypoints[1: ends["pregrasp"] + 1]
            hand = camera_base @ np.asarray(ur5.fk(to_pregrasp), np.float64) @ m.mount.T_flange_gripper
            c = m.config.collision
            if np.any(check_collisions(hand.astype(np.float32), m.scene_points, m.gripper, None, c.path_margin,
                                       c.backend)):
                rejections["hand meets the scene"] += 1
                continue
        trajectory = quintic.plan(waypoints, r.max_velocity, r.max_acceleration, r.rate_hz)
        marks = {name: float(trajectory.segment_ends[e - 1]) for name, e in ends.items()}
        joints = np.stack([waypoints[ends[name]] for name in ("pregrasp", "grasp", "lift")])
        return int(index), trajectory, marks, joints, dict(rejections)
    return None, None, {}, None, dict(rejections)


def _check_observation(obs: Observation) -> None:
    depth = np.asarray(obs.depth)
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"observation.depth: expected (H, W) float metres, got {depth.dtype} {depth.shape}")
    if obs.mask is None:
        raise ValueError("observation.mask: the target's mask is needed (stage 3: segmentation comes later)")
    if np.shape(obs.mask) != depth.shape or np.shape(obs.rgb)[:2] != depth.shape:
        raise ValueError(f"observation: rgb {np.shape(obs.rgb)}, depth {depth.shape} and mask {np.shape(obs.mask)} "
                         "must share (H, W)")
    if np.shape(obs.K) != (3, 3):
        raise ValueError(f"observation.K: expected (3, 3) intrinsics, got shape {np.shape(obs.K)}")


def _support_plane(config: PipelineConfig, T_base_camera, scene_points, object_points) -> SupportPlane:
    """Stage 8's support plane: ``collision.plane`` (checked: the camera on its free side), else the estimate
    (``support.estimate``), else none."""
    c = config.collision
    if c.plane is not None:
        plane = _plane_in_camera(np.asarray(c.plane, np.float64), c.plane_frame, T_base_camera)
        return SupportPlane(check_plane_faces_camera(plane), "given")
    if not config.support.estimate:
        return SupportPlane(None, "none", reason="none given and support.estimate is off")
    return estimate_support(scene_points, object_points, config.support, config.seed)


def _support_normal(plane, T_base_camera) -> np.ndarray | None:
    """Stage 9's up-normal (camera frame): the support plane's, else the base's +z, else None."""
    if plane is not None:
        return plane[:3]
    return None if T_base_camera is None else np.asarray(T_base_camera[2, :3], np.float64)


def _plane_in_camera(plane, frame: str, T_base_camera) -> np.ndarray:
    """(n, d) with free space n . p + d > 0, moved from ``frame`` into the camera frame."""
    if plane.shape != (4,) or not np.isclose(np.linalg.norm(plane[:3]), 1.0, atol=1e-6):
        raise ValueError(f"collision.plane: expected (a, b, c, d) with |(a, b, c)| = 1, got {plane.tolist()}")
    if frame == "camera":
        return plane
    if frame != "base":
        raise ValueError(f"collision.plane_frame: expected 'camera' or 'base', got {frame!r}")
    if T_base_camera is None:
        raise ValueError("collision.plane_frame = 'base' needs a robot pose (--joints or --camera-pose)")
    R, t = T_base_camera[:3, :3], T_base_camera[:3, 3]
    return np.append(R.T @ plane[:3], plane[3] + plane[:3] @ t)
