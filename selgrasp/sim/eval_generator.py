"""Grasp generators compared in simulated trials inside the printer (``selgrasp eval-generator``).

For every object and held-out scene seed: the object dropped on the bed of the full printer cell, one view
from in front of the printer (20-40 degrees above the bed, 0.3-0.4 m; D435 noise; the simulator's mask),
stages 4-8 of the pipeline (object cloud, outlier removal, scene cloud, 5 mm voxels) and, as the demo gives
the pipeline, the printer frame's CAD points (the gantry and posts the camera does not see). Every generator
gets the same observation and key and proposes ``candidates`` grasps; the same filter keeps those whose gripper,
at the grasp and along the approach from the pre-grasp 8 cm back (``collision.approach_checks`` more poses),
holds no scene point and stays above the bed's plane (stage 11), ranked by the generator's score. The best
``tested`` of them are tried free-floating (``TrialRunner``: hitting the printer fails). Per generator and
object:
  top1       fraction of scenes whose best grasp held; top10: fraction of the best-10 grasps that held
  coverage   fraction of the object's known-good grasps within ``coverage_distance`` m and
             ``coverage_angle`` rad (either finger assignment) of a tested grasp, positions compared between
             the pads; the known-good grasps are the held ones of ``grasp_data.label_object`` on the object
             (frameless cell, many views)
  coverage_auc  area under the success-coverage curve of 6-DOF GraspNet: the best k tested grasps, k =
             1..tested, success = fraction of them held, against the coverage they reach; mean over scenes
  collision_free  fraction of the generator's valid candidates the filter keeps
with Wilson 95 % intervals on the rates.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import jax
import numpy as np

from ..config import AntipodalConfig, GraspNetConfig, PipelineConfig
from ..kernels.collision import check_collisions
from ..kernels.plane import plane_collisions
from ..models.antipodal import AntipodalGenerator
from ..pipeline import object_cloud, scene_cloud
from ..robot.grippers import load_gripper
from ..types import Observation
from .camera import orbit, render
from .cell import build_cell, frame_points, object_poses, settle
from .grasp_data import GraspDataConfig, label_object
from .objects import load_object
from .pool import process_pool
from .trials import TrialConfig, TrialRunner

GENERATORS = ("graspnet", "graspnet_refined", "antipodal")


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """scenes: held-out scene seeds per object, from ``seed``; candidates: grasps each generator proposes;
    tested: best collision-free ones tried per scene; margin: the filter's clearance, m (the simulated fingers
    match the pipeline's gripper model to about 1 mm at rest and the hand follows its moves within 2 mm; 6 mm
    was chosen when a compliant weld let it overshoot 10 mm); coverage_distance m,
    coverage_angle rad; known_views and known_grasps: the labelling that finds the object's known-good
    grasps."""

    scenes: int = 10
    seed: int = 900_000
    candidates: int = 1000
    tested: int = 20
    margin: float = 0.006
    coverage_distance: float = 0.02
    coverage_angle: float = math.radians(30.0)
    known_views: int = 8
    known_grasps: int = 400


def wilson(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial rate (95 % for z = 1.96); (0, 1) when there are no trials."""
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return max(0.0, centre - half), min(1.0, centre + half)


def _front_camera(rng, target) -> np.ndarray:
    azimuth = np.pi + rng.uniform(-0.5, 0.5)
    elevation = np.radians(rng.uniform(20, 40))
    return orbit(target, azimuth, elevation, rng.uniform(0.3, 0.4))


def known_good_grasps(obj, seed: int, config: EvalConfig) -> np.ndarray:
    """``(H, 4, 4)`` T_object_grasp (object mesh frame) of the grasps that held when labelling ``obj``."""
    data = label_object(obj, seed, GraspDataConfig(views=config.known_views, grasps=config.known_grasps))
    T_world_object = data["T_world_object"]
    held = data["T_world_grasp"][data["success"]].astype(np.float64)
    return np.linalg.inv(T_world_object) @ held


def coverage(known: np.ndarray, tested: np.ndarray, distance: float, angle: float, depth: float) -> np.ndarray:
    """``(len(tested),)``: coverage of ``known (H, 4, 4)`` by the first k of ``tested (T, 4, 4)`` (same frame),
    k = 1..T: the fraction of known grasps within ``distance`` m and ``angle`` rad of one of them. Positions
    are compared ``depth`` m along the approach (between the pads; the base is far from the object)."""
    if len(known) == 0 or len(tested) == 0:
        return np.zeros(len(tested))
    a, b = (T[:, :3, 3] + depth * T[:, :3, 2] for T in (known, tested))
    near = np.linalg.norm(a[:, None] - b[None], axis=-1) <= distance
    relative = np.einsum("hji,tjk->htik", known[:, :3, :3], tested[:, :3, :3])
    cos = (np.trace(relative, axis1=-2, axis2=-1) - 1) / 2
    flipped = (relative[..., 0, 0] * -1 + relative[..., 1, 1] * -1 + relative[..., 2, 2] - 1) / 2  # turned by pi
    close = near & (np.maximum(cos, flipped) >= np.cos(angle))
    return np.cumsum(close, axis=1).astype(bool).mean(axis=0) if close.size else np.zeros(len(tested))


def _generators(gripper, names, candidates: int, weights):
    from ..models.graspnet import GraspNetGenerator, load_weights

    out = {}
    model = load_weights(weights) if any(n.startswith("graspnet") for n in names) else None
    for name in names:
        if name == "antipodal":
            out[name] = AntipodalGenerator(gripper, AntipodalConfig(num_candidates=candidates))
        elif name in ("graspnet", "graspnet_refined"):
            steps = GraspNetConfig().refine_steps if name == "graspnet_refined" else 0
            out[name] = GraspNetGenerator(gripper, GraspNetConfig(num_candidates=candidates, refine_steps=steps),
                                          model)
        else:
            raise ValueError(f"generators: expected names from {list(GENERATORS)}, got {name!r}")
    return out


def evaluate_scene(obj, scene_seed: int, known: np.ndarray, names, config: EvalConfig, weights=None) -> dict:
    """One scene of the ``SimObject`` ``obj`` for every generator of ``names``: {name: record} with the
    tested grasps' outcomes, the coverage curve, the candidate counts."""
    gripper = load_gripper()
    pipeline = PipelineConfig(seed=scene_seed)
    cell = build_cell([obj], seed=scene_seed, free_gripper=gripper)
    settle(cell)
    rng = np.random.default_rng(scene_seed)
    T_world_object = object_poses(cell)[0]
    target = obj.mesh.vertices.mean(axis=0) @ T_world_object[:3, :3].T + T_world_object[:3, 3]
    T_wc = _front_camera(rng, target)
    rgbd = render(cell, T_wc, noise=True, rng=rng)
    mask = rgbd.segmentation == 0
    obs = Observation(rgbd.rgb, rgbd.depth, rgbd.K, mask)
    points, inliers, normals = object_cloud(obs, pipeline)
    fixtures = (frame_points(cell) - T_wc[:3, 3]) @ T_wc[:3, :3]  # the printer's CAD, camera frame
    scene_points = np.concatenate([scene_cloud(obs, pipeline), fixtures])
    up = T_wc[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    bed = np.array([*up, T_wc[2, 3] - cell.printer.bed_top])  # camera frame: n . p + d > 0 above the bed
    hull = gripper.hull_vertices()
    runner = TrialRunner(cell, config=TrialConfig())
    known_world = T_world_object @ known
    depth = float(np.asarray(gripper.finger_offset(np.array([gripper.max_width])))[0, 2])
    records = {}
    for name, generator in _generators(gripper, names, config.candidates, weights).items():
        kwargs = dict(scene_points=scene_points, support_plane=bed) if name == "graspnet_refined" else {}
        grasps = generator(jax.random.key(scene_seed), points, inliers, normals, up, **kwargs)
        poses, widths = np.asarray(grasps.poses, np.float64), np.asarray(grasps.widths, np.float64)
        valid = np.asarray(grasps.valid) & bool(mask.sum() >= 50)
        free = valid.copy()
        for back in np.linspace(0.0, runner.config.pregrasp_distance, pipeline.collision.approach_checks + 1):
            P = poses.copy()
            P[:, :3, 3] -= back * poses[:, :3, 2]
            free[free] &= ~check_collisions(P[free], scene_points, gripper, widths[free], config.margin, "jax")
            free[free] &= ~np.asarray(plane_collisions(P[free], widths[free], *hull, gripper.sdf(), bed,
                                                       config.margin))
        order = np.flatnonzero(free)[np.argsort(-np.asarray(grasps.scores)[free], kind="stable")][: config.tested]
        T_world = T_wc @ poses[order]
        results = [runner.run(T, w) for T, w in zip(T_world, widths[order], strict=True)]
        held = np.array([r.success for r in results], bool)
        records[name] = dict(held=held.tolist(), reasons=[r.reason for r in results],
                             coverage=coverage(known_world, T_world, config.coverage_distance,
                                               config.coverage_angle, depth).tolist(),
                             valid=int(valid.sum()), collision_free=int(free.sum()),
                             scores=np.asarray(grasps.scores)[order].round(4).tolist())
    return records


def curve_area(held, cover) -> float:
    """Area under success (fraction held among the best k) against coverage (of the best k), k = 1..T,
    from coverage 0 (where the curve starts at the best grasp's success)."""
    if len(held) == 0:
        return 0.0
    success = np.cumsum(held) / np.arange(1, len(held) + 1)
    x = np.concatenate([[0.0], cover])
    y = np.concatenate([[success[0]], success])
    return float(np.sum(np.diff(x) * (y[1:] + y[:-1]) / 2))


def summarise(scenes: dict) -> dict:
    """{generator: {object: metrics}} from {object: [scene records]} (see the module docstring)."""
    out: dict = {}
    for obj, records in scenes.items():
        for name in records[0]:
            rows = [r[name] for r in records]
            top1 = sum(bool(r["held"][:1] and r["held"][0]) for r in rows)
            top10 = [h for r in rows for h in r["held"][:10]]
            trials = sum(len(r["held"]) for r in rows)
            valid, free = sum(r["valid"] for r in rows), sum(r["collision_free"] for r in rows)
            out.setdefault(name, {})[obj] = dict(
                top1=top1 / len(rows), top1_ci=wilson(top1, len(rows)),
                top10=float(np.mean(top10)) if top10 else 0.0, top10_ci=wilson(int(np.sum(top10)), len(top10)),
                coverage=float(np.mean([r["coverage"][-1] if r["coverage"] else 0.0 for r in rows])),
                coverage_auc=float(np.mean([curve_area(r["held"], r["coverage"]) for r in rows])),
                collision_free=free / max(valid, 1), trials=trials, scenes=len(rows))
    return out


def _scene_job(job):
    return job[0], evaluate_scene(*job[1:])


def _known_job(job):
    obj, seed, config = job
    return known_good_grasps(obj, seed, config)


def evaluate_generators(paths, names=GENERATORS, config: EvalConfig | None = None, weights=None,
                        workers: int = 1, progress=None) -> tuple[dict, dict]:
    """Every generator of ``names`` on every object mesh of ``paths`` (see the module docstring). Returns
    ``(summary, scenes)``: {generator: {object stem: metrics}} and {object stem: [per-scene records]}."""
    config = config or EvalConfig()
    paths = [Path(p) for p in paths]
    stems = [p.stem for p in paths]
    if len(set(stems)) != len(stems):
        raise ValueError(f"objects: file stems name the objects and must differ, got {stems}")
    objects = [load_object(p) for p in paths]  # once each: a mesh that is not bundled is decomposed (slow)
    pool = None
    if workers > 1:
        pool = process_pool(workers)
    run = pool.map if pool else map
    known = list(run(_known_job, [(obj, config.seed - 1 - k, config) for k, obj in enumerate(objects)]))
    if progress:
        progress("known-good grasps: " + ", ".join(f"{s} {len(v)}" for s, v in zip(stems, known, strict=True)))
    jobs = [(stem, obj, config.seed + s, good, tuple(names), config, weights)
            for stem, obj, good in zip(stems, objects, known, strict=True) for s in range(config.scenes)]
    scenes: dict = {}
    for k, (stem, records) in enumerate(run(_scene_job, jobs), start=1):
        scenes.setdefault(stem, []).append(records)
        if progress:
            progress(f"{stem} scene {len(scenes[stem])}/{config.scenes} ({k}/{len(jobs)}): "
                     + ", ".join(f"{n} {sum(r['held'][:1])}/{len(r['held'][:1])}" for n, r in records.items()))
    if pool:
        pool.shutdown()
    return summarise(scenes), scenes


def eval_figures(summary: dict, scenes: dict, out) -> list[Path]:
    """``out/top1.png`` (top-1 and top-10 per object and generator, Wilson intervals) and
    ``out/success_coverage.png`` (each generator's success-coverage curve, pooled over scenes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    names, objects = list(summary), list(scenes)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), sharey=True)
    width = 0.8 / max(len(names), 1)
    for ax, metric in zip(axes, ("top1", "top10"), strict=True):
        for k, name in enumerate(names):
            rates = np.array([summary[name][o][metric] for o in objects])
            ci = np.array([summary[name][o][f"{metric}_ci"] for o in objects]).reshape(-1, 2)
            x = np.arange(len(objects)) + (k - (len(names) - 1) / 2) * width
            ax.bar(x, rates, width, label=name, yerr=np.abs(ci.T - rates), capsize=2)
        ax.set_xticks(np.arange(len(objects)), objects, rotation=30, fontsize=8)
        ax.set_title(f"{metric} success in simulated trials", fontsize=9)
    axes[0].set_ylabel("success rate")
    axes[0].legend(fontsize=8)
    paths = [out / "top1.png"]
    fig.savefig(paths[0], dpi=100, bbox_inches="tight")
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5, 4))
    for name in names:
        rows = [r[name] for records in scenes.values() for r in records if r[name]["held"]]
        if not rows:
            continue
        T = max(len(r["held"]) for r in rows)
        success = [np.mean([np.mean(r["held"][:k]) for r in rows if len(r["held"]) >= k]) for k in range(1, T + 1)]
        cover = [np.mean([r["coverage"][k - 1] for r in rows if len(r["held"]) >= k]) for k in range(1, T + 1)]
        ax.plot(cover, success, marker=".", label=name)
    ax.set_xlabel("coverage of known-good grasps")
    ax.set_ylabel("success of the best k")
    ax.set_title("success-coverage (k = 1 .. tested)", fontsize=9)
    ax.legend(fontsize=8)
    paths.append(out / "success_coverage.png")
    fig.savefig(paths[1], dpi=100, bbox_inches="tight")
    plt.close(fig)
    return paths
