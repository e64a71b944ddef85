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

Modules: ``perception`` (stages 1, 4-8), ``filters`` (10-11), ``motion`` (12-13); this one runs them in order
and gathers the ``PlanResult``.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable

import jax
import numpy as np

from ..config import PipelineConfig
from ..kernels import quintic
from ..models import generator_name, make_generator
from ..models.combined import CombinedGenerator
from ..models.protocol import GraspGenerator, scene_arguments
from ..types import Grasps, Observation
from .filters import collision_stage, score_and_orientation
from .motion import MOTION_ATTEMPTS, MotionInputs, Reach, plan_motion, reachability
from .perception import Perception, RobotState, perceive
from .rejections import first_failures, generation
from .support import SupportPlane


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
    seen = perceive(stage, observation, config, robot_state or RobotState(), known_obstacles)
    if generator is None:  # the result's config names the generator that ran ("auto" resolved)
        known = "given" if seen.support.source == "given" or seen.T_base_camera is not None else (
            "estimated" if seen.up is not None else None)  # see PipelineConfig
        config = dataclasses.replace(config, grasp_generator=generator_name(config, known))
        generator = make_generator(config, seen.gripper)
    if isinstance(generator, CombinedGenerator) and generator.lazy:  # the first alone, both where it has no plan
        perceived, started = dict(stage.timings_ms), time.perf_counter()
        alone = _plan_with(stage, generator.first, seen, config)
        if alone.chosen is not None:
            return alone
        stage.timings_ms = {**perceived, FIRST_ALONE: 1e3 * (time.perf_counter() - started)}
        generator = generator.both(alone.grasps)  # the first's grasps again, the second's added
    return _plan_with(stage, generator, seen, config)


def _plan_with(stage: _Stages, generator, seen: Perception, config: PipelineConfig) -> PlanResult:
    """Stages 9-13 with ``generator`` on what stages 1-8 saw."""
    # the learned generator refines against the scene (and plane)
    generator = functools.partial(generator, **scene_arguments(generator, seen.scene_points, seen.support.plane))
    key_grasps = jax.random.split(jax.random.key(config.seed))[1]
    grasps = stage("9 grasp generation", generator, key_grasps, seen.points, seen.inliers, seen.normals, seen.up)
    grasps = Grasps(*(None if a is None else np.asarray(a) for a in grasps))
    filtered = score_and_orientation(stage, grasps, seen, config)
    keep = filtered.keep
    rejections = {"9 grasp generation": generation(grasps), "10 score and orientation filter": filtered.rejections}
    clear, closes_clear = collision_stage(stage, grasps, keep, seen, config)
    rejections["11 collision check"] = first_failures(keep, list(clear.items()))
    masks = {"generated": grasps.valid, "score": filtered.score_ok, "orientation": keep}
    masks["collision_free"] = survivors = keep & np.logical_and.reduce(list(clear.values()))
    reach = None
    if seen.T_base_camera is not None:
        reach = stage("12-13 base frame, IK and arm clearance", reachability, grasps.poses, seen.T_base_camera,
                      seen.q_current, seen.mount, config, seen.scene_points, survivors)
        rejections["12-13 IK and arm clearance"] = first_failures(survivors, [
            ("no IK (entry, pre-grasp, grasp or lift)", np.isfinite(reach.cost)),
            ("the arm meets the scene or goes below robot.min_link_height", reach.clear)])
        masks["reachable"] = survivors = survivors & reach.reachable()
    idx = np.flatnonzero(survivors)
    tiebreak = reach.cost[idx] if reach is not None else np.zeros(len(idx))
    ranking = idx[np.lexsort((tiebreak, filtered.rotation[idx], -grasps.ranking_key()[idx], ~closes_clear[idx],
                              grasps.tiers()[idx]))]
    chosen, trajectory, marks, path_rejections = int(ranking[0]) if len(ranking) else None, None, {}, {}
    if reach is not None and len(ranking):
        chosen, trajectory, marks, path_rejections = _stage13(stage, ranking, grasps, seen, config, reach)
        rejections["13 path"] = dict(path_rejections)
        if chosen is None and len(ranking) > MOTION_ATTEMPTS:
            rejections["13 path"][f"not tried (beyond the best {MOTION_ATTEMPTS})"] = len(ranking) - MOTION_ATTEMPTS
    counts = {**seen.counts, "candidates": len(grasps.valid)}
    counts.update({f"grasps_{name}": int(m.sum()) for name, m in masks.items()})
    result = PlanResult(config, grasps, masks, filtered.approach, filtered.rotation, counts, stage.timings_ms,
                        seen.object_points, seen.scene_points, ranking, chosen, seen.T_base_camera, seen.q_current,
                        None if reach is None else reach.joints, None if reach is None else reach.cost, trajectory,
                        marks, path_rejections, seen.support, rejections)
    stage.finish()  # last: the result's timings, the same dict, then hold all of run()'s time but its return
    return result


def _stage13(stage: _Stages, ranking, grasps: Grasps, seen: Perception, config: PipelineConfig, reach: Reach):
    """Stage 13 over the ``ranking``: (chosen or None, trajectory, marks, path rejections); the chosen grasp's
    joints in ``reach.joints`` become those its trajectory reaches."""
    motion = MotionInputs(config, seen.gripper, seen.mount, seen.scene, grasps.poses, reach.joints,
                          seen.T_base_camera, seen.q_current, reach.arm)
    chosen, trajectory, marks, joints, path_rejections = stage("13 quintic trajectory", plan_motion, ranking, motion)
    if chosen is not None:
        reach.joints[chosen] = joints
    return chosen, trajectory, marks, path_rejections
