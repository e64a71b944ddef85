"""Stages 10-11 of ``run``: the score and orientation filter, then the collision check of its survivors.

Poses are ``T_camera_grasp`` (camera frame, metres), G candidates.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from ..config import PipelineConfig
from ..kernels.collision import check_collisions
from ..kernels.orientation import stage10_mask
from ..kernels.plane import plane_collisions
from ..types import Grasps
from .perception import Perception
from .rejections import first_failures

CLOSING_POINTS = 512  # target points the closing hand is stopped by at stage 11 (evenly spaced rows)


class Filtered(NamedTuple):
    """Stage 10's answer: keep (G,) bool, the survivors; score_ok (G,) bool; approach and rotation (G,)
    rad, against the current gripper orientation; rejections {reason: count}."""

    keep: np.ndarray
    score_ok: np.ndarray
    approach: np.ndarray
    rotation: np.ndarray
    rejections: dict


def score_and_orientation(stage: Callable, grasps: Grasps, seen: Perception, config: PipelineConfig) -> Filtered:
    """Stage 10: score > ``filters.min_score``, the approach and the rotation near the current gripper's, and
    no approach rising more than ``filters.max_approach_rise`` from the support plane (timed by ``stage``)."""
    f, plane = config.filters, seen.support.plane
    keep, score_ok, _, approach, rotation = (np.asarray(a) for a in stage(
        "10 score and orientation filter", stage10_mask, grasps.valid, grasps.scores, grasps.poses,
        seen.mount.T_camera_gripper[:3, :3], f.min_score, f.max_approach_angle, f.max_rotation_angle))
    rise = np.zeros(len(keep)) if plane is None else grasps.poses[:, :3, 2] @ plane[:3]  # sin of the rise
    from_above = rise <= np.sin(f.max_approach_rise)
    rejections = first_failures(grasps.valid, [
        (f"score <= {f.min_score:g}", score_ok),
        (f"approach more than {np.degrees(f.max_approach_angle):.0f} deg off the gripper's",
         approach <= f.max_approach_angle),
        (f"rotation more than {np.degrees(f.max_rotation_angle):.0f} deg off the gripper's",
         rotation <= f.max_rotation_angle),
        (f"approach rising more than {np.degrees(f.max_approach_rise):.0f} deg from the support", from_above)])
    return Filtered(keep & from_above, score_ok, approach, rotation, rejections)  # no hand comes up from under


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


def collision_stage(stage: Callable, grasps: Grasps, keep, seen: Perception,
                    config: PipelineConfig) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Stage 11 on stage 10's survivors ``keep (G,)``: ``{reason: clear (G,) bool}`` for each test, in order
    (True where it passes or was not run; the hand closes on ``seen.object_points``, the target's cloud), and
    ``(G,)`` bool: the hand closed fully stays above the plane too (a grasp the ranking prefers: should the
    target slip or be narrower than its cloud, the fingers do not dig into the support)."""
    c, G, gripper, plane = config.collision, len(grasps.poses), seen.gripper, seen.support.plane
    kept = np.flatnonzero(keep)  # the grids check stage 10's survivors only
    every_path, every_width = _approach_corridor(grasps.poses, grasps.widths, c.approach_checks,
                                                 config.robot.pregrasp_distance)
    on_kept = (np.arange(c.approach_checks + 1)[:, None] * G + kept).ravel()  # the survivors' rows, same order
    hit = np.asarray(stage("11 collision check", check_collisions, every_path[on_kept], seen.scene, gripper,
                           every_width[on_kept], c.margin, c.backend)).reshape(c.approach_checks + 1, len(kept))
    clear = {name: np.ones(G, bool) for name in ("scene points inside the hand at the grasp",
                                                  "scene points inside the hand on the approach")}
    clear["scene points inside the hand at the grasp"][kept] = ~hit[0]
    clear["scene points inside the hand on the approach"][kept] = ~hit[1:].any(axis=0)
    closes_clear = np.ones(G, bool)
    if plane is not None:  # open along the approach; at the grasp closed on the target and closed fully (the
        fixed_v, finger_v = gripper.hull_vertices()  # 2F-140's pads go deeper closing); one kernel shape
        target = seen.object_points  # every candidate and few of its points: few compiled shapes
        sample = target[np.linspace(0, len(target) - 1, min(len(target), CLOSING_POINTS), dtype=int)]
        closed = stage("11 the hand closed on the target", gripper.closed_widths, grasps.poses, grasps.widths, sample)
        poses_plane = np.concatenate([every_path, grasps.poses, grasps.poses])
        widths_plane = np.concatenate([every_width, closed, np.zeros_like(closed)])
        below = np.asarray(stage("11 collision check (plane)", plane_collisions, poses_plane, widths_plane, fixed_v,
                                 finger_v, gripper.sdf(), plane, seen.plane_margin)).reshape(-1, G)
        clear["the hand below the support plane"] = ~below[:-1].any(axis=0)
        closes_clear = ~below[-1]
    if seen.obstacles is not None:  # lifting, the object goes with the hand: only the fixtures can be hit
        clear["lifting into the known obstacles"] = np.ones(G, bool)
        clear["lifting into the known obstacles"][kept] = ~np.asarray(stage(
            "11 collision check (lift)", check_collisions, _lifted(grasps.poses[kept], seen.T_base_camera,
                                                                   config.robot.lift_height),
            seen.obstacles, gripper, grasps.widths[kept], c.margin, c.backend))
    return clear, closes_clear
