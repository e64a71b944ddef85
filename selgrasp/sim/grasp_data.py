"""Training data for the learned grasp generator: procedural objects, their views and labelled grasps.

For each object (``selgrasp.sim.procedural``, drawn from the object's seed): a cell with the bed and the free
gripper (no printer frame: the object is seen and grasped from every side), the object dropped and settled;
``views`` single-view observations as the pipeline sees them (camera at 0.3-0.5 m, 25-65 degrees above the
bed, any azimuth, any roll about the optical axis; D435 noise; the simulator's mask; stages 4-6 of the
pipeline: back-projection, outlier removal) kept as ``points`` of ``POINTS`` inliers; candidate grasps from
the antipodal sampler on every view (the pipeline's stage 9), copies of them perturbed by ~1 cm / 10 degrees,
and random grasps aimed at the object; every candidate labelled by a free-floating trial (``TrialRunner``).

One shard per object, ``DIR/object_<seed>.npz``:
  points          (V, POINTS, 3) float16, camera frame of each view, m
  T_world_camera  (V, 4, 4) float32
  T_world_grasp   (G, 4, 4) float32 (grasp frame at the gripper base, +z approach, +x closing)
  T_world_object  (4, 4) float32, the settled object's mesh frame
  widths          (G,) float32 m;  source (G,) int8: 0 antipodal, 1 perturbed, 2 random
  success         (G,) bool;       reason (G,) int8, index into ``REASONS``
  kind, size, seed                 the object's kind, largest extent (m) and seed
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import numpy as np
from scipy.spatial.transform import Rotation

from ..config import PipelineConfig
from ..models.antipodal import AntipodalGenerator
from ..pipeline import object_cloud
from ..robot.grippers import load_gripper
from ..types import Observation
from .camera import orbit, render
from .cell import build_cell, object_poses, settle
from .objects import SimObject
from .procedural import random_object
from .trials import TrialRunner

POINTS = 1024
REASONS = ("held", "collision at pre-grasp", "hit the printer", "nothing grasped", "dropped", "slipped")


@dataclasses.dataclass(frozen=True)
class GraspDataConfig:
    """views: observations per object; grasps: labelled candidates per object, of which ``perturbed`` and
    ``random`` are fractions; position_noise m and angle_noise rad of the perturbed copies."""

    views: int = 4
    grasps: int = 160
    perturbed: float = 0.2
    random: float = 0.1
    position_noise: float = 0.01
    angle_noise: float = np.radians(10.0)


def _camera_pose(rng: np.random.Generator, target: np.ndarray) -> np.ndarray:
    azimuth, elevation = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(25, 65))
    T = orbit(target, azimuth, elevation, rng.uniform(0.3, 0.5))
    roll = np.eye(4)
    roll[:3, :3] = Rotation.from_euler("z", rng.uniform(0, 2 * np.pi)).as_matrix()
    return T @ roll


def _random_grasps(rng, surface: np.ndarray, count: int, pad_depth: float) -> np.ndarray:
    """Grasps whose pads' centre sits on a random surface point with random approach and closing axes."""
    R = Rotation.random(count, random_state=rng).as_matrix()
    T = np.tile(np.eye(4), (count, 1, 1))
    T[:, :3, :3] = R
    centre = surface[rng.integers(len(surface), size=count)] + rng.normal(0, 0.005, (count, 3))
    T[:, :3, 3] = centre - pad_depth * R[:, :, 2]
    return T


def _perturb(rng, T: np.ndarray, cfg: GraspDataConfig) -> np.ndarray:
    out = T.copy()
    turn = Rotation.from_rotvec(rng.normal(0, cfg.angle_noise, (len(T), 3))).as_matrix()
    out[:, :3, :3] = turn @ T[:, :3, :3]
    out[:, :3, 3] += rng.normal(0, cfg.position_noise, (len(T), 3))
    return out


def make_object_data(seed: int, config: GraspDataConfig | None = None) -> dict:
    """The shard of the object drawn from ``seed`` (see the module docstring), as a dict of arrays."""
    rng = np.random.default_rng(seed)
    return label_object(random_object(rng), seed, config, rng)


def label_object(obj: SimObject, seed: int, config: GraspDataConfig | None = None,
                 rng: np.random.Generator | None = None) -> dict:
    """Views and labelled grasps of ``obj`` dropped on the bed of a frameless cell from ``seed`` (the module
    docstring's recipe; ``rng`` draws the views and grasps, default one from ``seed``), as a shard's dict."""
    cfg = config or GraspDataConfig()
    rng = rng if rng is not None else np.random.default_rng(seed)
    gripper = load_gripper()
    cell = build_cell([obj], seed=seed, free_gripper=gripper, frame=False)
    settle(cell)
    T_obj = object_poses(cell)[0]
    surface = obj.mesh.sample(2000, seed=seed) @ T_obj[:3, :3].T + T_obj[:3, 3]
    target = surface.mean(axis=0)
    pipeline = PipelineConfig()
    generator = AntipodalGenerator(gripper, pipeline.generator)
    up = np.array([0.0, 0.0, 1.0])
    views, cameras, candidates = [], [], []
    for v in range(cfg.views * 3):  # views where the object is seen too little are drawn again
        if len(views) == cfg.views:
            break
        T_wc = _camera_pose(rng, target)
        rgbd = render(cell, T_wc, noise=True, rng=rng)
        mask = rgbd.segmentation == 0
        if mask.sum() < 50:
            continue
        points, inliers, normals = (np.asarray(a) for a in object_cloud(
            Observation(rgbd.rgb, rgbd.depth, rgbd.K, mask), pipeline))
        if inliers.sum() < 50:
            continue
        keep = rng.choice(np.flatnonzero(inliers), POINTS, replace=inliers.sum() < POINTS)
        views.append(points[keep])
        cameras.append(T_wc)
        grasps = generator(jax.random.key(seed * 100 + v), points, inliers, normals, T_wc[:3, :3].T @ up)
        ok = np.flatnonzero(np.asarray(grasps.valid))
        poses = T_wc @ np.asarray(grasps.poses)[ok]
        candidates.append((poses, np.asarray(grasps.widths)[ok], np.asarray(grasps.scores)[ok]))
    if not views:
        raise RuntimeError(f"seed {seed}: the object was seen from none of {cfg.views * 3} camera poses")
    n_random = int(round(cfg.random * cfg.grasps))
    n_perturbed = int(round(cfg.perturbed * cfg.grasps))
    poses = np.concatenate([c[0] for c in candidates]) if candidates else np.zeros((0, 4, 4))
    widths = np.concatenate([c[1] for c in candidates]) if candidates else np.zeros(0)
    n_antipodal = min(len(poses), cfg.grasps - n_random - n_perturbed)
    pick = rng.choice(len(poses), n_antipodal, replace=False) if n_antipodal else np.zeros(0, int)
    parents = rng.choice(pick, n_perturbed) if n_antipodal else np.zeros(0, int)
    n_random = cfg.grasps - n_antipodal - len(parents)
    pad_depth = float(np.asarray(gripper.finger_offset(np.array([gripper.max_width])))[0, 2])
    T_world_grasp = np.concatenate([poses[pick], _perturb(rng, poses[parents], cfg),
                                    _random_grasps(rng, surface, n_random, pad_depth)])
    grasp_widths = np.concatenate([widths[pick], widths[parents], np.full(n_random, gripper.max_width)])
    source = np.repeat(np.arange(3, dtype=np.int8), [len(pick), len(parents), n_random])
    runner = TrialRunner(cell)
    results = [runner.run(T, w) for T, w in zip(T_world_grasp, grasp_widths, strict=True)]
    return dict(points=np.stack(views).astype(np.float16), T_world_camera=np.stack(cameras).astype(np.float32),
                T_world_grasp=T_world_grasp.astype(np.float32), T_world_object=T_obj.astype(np.float32),
                widths=grasp_widths.astype(np.float32),
                source=source, success=np.array([r.success for r in results]),
                reason=np.array([REASONS.index(r.reason) for r in results], np.int8),
                kind=np.array(obj.name), size=np.float32(np.ptp(surface, 0).max()),
                seed=np.int64(seed))


def _write_shard(job) -> tuple[int, int, int]:
    seed, out, config = job
    data = make_object_data(seed, config)
    np.savez_compressed(Path(out) / f"object_{seed:06d}.npz", **data)
    return seed, int(data["success"].sum()), len(data["success"])


def make_grasp_data(out, objects: int, seed: int = 0, config: GraspDataConfig | None = None, workers: int = 1,
                    progress=None) -> dict:
    """Write the shards of ``objects`` objects (seeds ``seed`` .. ``seed + objects - 1``) under ``out``, by
    ``workers`` processes; shards already there are kept (a run can be resumed). Returns the summary also
    written to ``out/summary.json``: objects, grasps, successes."""
    if objects < 1:
        raise ValueError(f"objects: expected >= 1, got {objects}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    config = config or GraspDataConfig()
    jobs = [(s, str(out), config) for s in range(seed, seed + objects) if not (out / f"object_{s:06d}.npz").exists()]
    if workers <= 1:
        done = map(_write_shard, jobs)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
        done = pool.map(_write_shard, jobs)
    for k, (s, good, total) in enumerate(done, start=1):
        if progress:
            progress(f"object {s}: {good}/{total} held ({k}/{len(jobs)})")
    if workers > 1:
        pool.shutdown()
    shards = map(np.load, sorted(out.glob("object_*.npz")))
    totals = np.array([(int(d["success"].sum()), len(d["success"])) for d in shards])
    summary = dict(objects=len(totals), grasps=int(totals[:, 1].sum()), successes=int(totals[:, 0].sum()))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary
