"""Stages 1 and 4-8 of ``run``: where the arm is, the target's cloud and the scene's, the support plane.

Every cloud here is in the camera frame, metres, unless its name says otherwise.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..config import PipelineConfig
from ..kernels.backproject import backproject, random_subset
from ..kernels.normals import contour_normals, estimate_normals
from ..kernels.outliers import statistical_inliers
from ..kernels.point_cloud import PointCloud
from ..kernels.sdf_grid import grid_box, gripper_distance
from ..kernels.voxel import MAX_CELLS, voxel_downsample
from ..robot import ur5
from ..robot.gripper import GripperModel
from ..robot.grippers import load_gripper
from ..robot.mount import HandEyeMount
from ..transforms import check_rigid_poses, invert_rigid, transform_points
from ..types import Observation
from .support import SupportPlane, check_plane_faces_camera, estimate_support


@dataclasses.dataclass(frozen=True)
class RobotState:
    """Where the arm is (stage 1): ``joints (6,)`` rad, or ``T_base_camera (4, 4)`` m; at most one."""

    joints: np.ndarray | None = None
    T_base_camera: np.ndarray | None = None


class Perception(NamedTuple):
    """What stages 1-8 give stages 9-13 (``perceive``); camera frame, metres.

    q_current (6,) rad and T_base_camera (4, 4): the arm now (None without a robot pose); gripper, mount;
    points (N, 3), inliers (N,) bool, normals (N, 3): the target's cloud as the generator takes it;
    object_points (N_f, 3): its inliers; scene_points (K, 3): the downsampled scene and the known obstacles,
    and ``scene``, the same as the ``PointCloud`` stages 11 and 13 check against (made once); obstacles
    (M, 3) or None: the known obstacles alone; support: the support plane; up (3,) or None: stage 9's
    up-normal; plane_margin: the clearance the hand keeps from the plane, m; counts: the points per stage.
    """

    q_current: np.ndarray | None
    T_base_camera: np.ndarray | None
    gripper: GripperModel
    mount: HandEyeMount
    points: jax.Array
    inliers: jax.Array
    normals: jax.Array
    object_points: np.ndarray
    scene_points: np.ndarray
    scene: PointCloud
    obstacles: np.ndarray | None
    support: SupportPlane
    up: np.ndarray | None
    plane_margin: float
    counts: dict


def perceive(stage: Callable, observation: Observation, config: PipelineConfig, robot_state: RobotState,
             known_obstacles: np.ndarray | None) -> Perception:
    """Stages 1 and 4-8 as ``run`` does them, each timed by ``stage(name, fn, *args)``; the arguments as
    ``run``'s."""
    check_observation(observation)
    gripper, mount, p = load_gripper(config.gripper), hand_eye_mount(config), config.perception
    q_current, T_base_camera = stage("1 current gripper pose", current_joints, robot_state, mount, config)
    points, valid, contour, on_contour = stage("4-5 masked back-projection", _object_cloud, _object_key(config),
                                               observation, config)
    inliers = stage("6 outlier removal", statistical_inliers, points, valid, p.nb_neighbors, p.std_ratio)
    normals = stage("6 normals", _object_normals, points, inliers, contour, on_contour, config)
    scene, scene_valid = stage("7 scene cloud", _scene_cloud, observation, config)
    scene_points = stage("8 voxel downsampling", _downsample, scene, scene_valid, config, gripper,
                         mount.T_camera_gripper)
    object_points = np.asarray(points)[np.asarray(inliers)]  # N_f, compacted on the host
    support = stage("8 support plane", support_plane, config, T_base_camera, scene_points,
                    object_points)  # what the camera sees, not the known obstacles
    obstacles = None
    if known_obstacles is not None:
        obstacles = _obstacles_in_camera(known_obstacles, T_base_camera)
        scene_points = np.concatenate([scene_points, obstacles])
    c = config.collision
    plane_margin = max(c.margin, config.support.clearance) if support.source == "estimated" else c.margin
    counts = {"object_points": int(np.sum(valid)), "object_points_filtered": int(np.sum(inliers)),
              "scene_points": int(np.sum(scene_valid)), "scene_points_downsampled": len(scene_points)}
    return Perception(q_current, T_base_camera, gripper, mount, points, inliers, normals, object_points, scene_points,
                      PointCloud(scene_points), obstacles, support, _support_normal(support.plane, T_base_camera),
                      plane_margin, counts)


def _object_key(config: PipelineConfig):
    """Stages 4-5's random key (stage 9 takes the other half of the seed's split)."""
    return jax.random.split(jax.random.key(config.seed))[0]


def hand_eye_mount(config: PipelineConfig) -> HandEyeMount:
    """The gripper and camera on the flange, as ``config.robot`` gives them (else the default mount)."""
    r = config.robot
    kwargs = {k: np.asarray(getattr(r, k), float) for k in ("T_flange_gripper", "T_gripper_camera")
              if getattr(r, k) is not None}
    return HandEyeMount(**kwargs)


def current_joints(state: RobotState, mount: HandEyeMount, config: PipelineConfig):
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
    check_observation(observation)
    p = config.perception
    points, valid, contour, on_contour = _object_cloud(_object_key(config), observation, config)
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


def _reach(sdf) -> float:
    """Distance from the gripper origin beyond which no point can be inside any of its grids, m."""
    def farthest_corner(grid):
        per_axis = np.stack(grid_box(np, grid, np.float64), axis=1)  # (3, 2): each axis's low and high
        corners = np.stack(np.meshgrid(*per_axis, indexing="ij"), -1).reshape(-1, 3)
        return np.linalg.norm(corners, axis=1).max()

    finger_shift = np.linalg.norm(np.asarray(sdf.finger_offsets), axis=1).max()
    return float(max(farthest_corner(sdf.fixed), farthest_corner(sdf.finger) + finger_shift))


def _obstacles_in_camera(points, T_base_camera) -> np.ndarray:
    points = np.asarray(points, np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
        raise ValueError(f"known_obstacles: expected (M, 3) finite points in metres, got shape {points.shape}")
    if T_base_camera is None:
        raise ValueError("known_obstacles are in the base frame: give a robot pose (joints or T_base_camera)")
    return transform_points(invert_rigid(T_base_camera), points).astype(np.float32)


def check_observation(obs: Observation) -> None:
    """Raise ``ValueError`` naming what is wrong with ``obs``: the depth, the target's mask, the shapes, K."""
    depth = np.asarray(obs.depth)
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"observation.depth: expected (H, W) float metres, got {depth.dtype} {depth.shape}")
    if obs.mask is None:
        raise ValueError("observation.mask: the target's mask is needed (stage 3: the user's, or an "
                         "instance of selgrasp.models.segmentation's)")
    if np.shape(obs.mask) != depth.shape or np.shape(obs.rgb)[:2] != depth.shape:
        raise ValueError(f"observation: rgb {np.shape(obs.rgb)}, depth {depth.shape} and mask {np.shape(obs.mask)} "
                         "must share (H, W)")
    if np.shape(obs.K) != (3, 3):
        raise ValueError(f"observation.K: expected (3, 3) intrinsics, got shape {np.shape(obs.K)}")


def support_plane(config: PipelineConfig, T_base_camera, scene_points, object_points) -> SupportPlane:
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
