"""Grasp generators compared in simulated trials (``selgrasp eval-generator``), inside the printer or on a table.

For every object and held-out scene seed, in ``EvalConfig.setting``:
- "printer": the object dropped on the bed of the full printer cell, one view from in front of the printer
  (20-40 degrees above the bed, 0.3-0.4 m), and, as the demo gives the pipeline, the printer frame's CAD points
  (the gantry and posts the camera does not see);
- "table": the object dropped among ``clutter`` other procedural objects (any kind, 4-12 cm) on a 60 cm table
  slab (``cell.TABLETOP``), one view from a wrist's or a fixed camera's 0.35-1.0 m, 25-75 degrees down (as
  ``make-grasp-data --clutter``'s views);
- "bin": the same in a 40 cm tote with 12 cm walls (``cell.TOTE``), seen 50-85 degrees down (``--bin``'s views);
- "shelf": the same on a shelf's 40 cm compartment (``cell.SHELF``), seen from its open front 5-25 degrees above
  level, 0.3-0.5 m (``--shelf``'s views);
then D435 noise, the simulator's mask and stages 4-8 of the pipeline (object cloud, outlier removal, scene
cloud, 5 mm voxels). Every generator gets the same observation, key, scene cloud and support (a model that
sees the scene gets the scene cloud; only "graspnet_refined" refines) and proposes ``candidates`` grasps;
the same filter keeps those whose gripper, at the grasp and along the approach from the pre-grasp 8 cm back
(``collision.approach_checks`` more poses), holds no scene point and stays above the support's plane (stage
11), ranked by the generator's ``ranking_key`` (the sampler's centring priority, the learned generator's
score). The best ``tested`` of them are tried free-floating (``TrialRunner``; in the printer, hitting it
fails). Per generator and object:
  top1       fraction of scenes whose best grasp held; top10: fraction of the best-10 grasps that held
  coverage   fraction of the object's known-good grasps within ``coverage_distance`` m and
             ``coverage_angle`` rad (either finger assignment) of a tested grasp, positions compared between
             the pads; the known-good grasps are the held ones of ``grasp_data.label_object`` on the object
             (frameless cell, many views)
  coverage_auc  area under the success-coverage curve of 6-DOF GraspNet: the best k tested grasps, k =
             1..tested, success = fraction of them held, against the coverage they reach; mean over scenes
  collision_free  fraction of the generator's valid candidates the filter keeps
  between    fraction of the tested grasps with the object between the pads: at least ``MIN_BETWEEN`` of
             ``SURFACE_SAMPLES`` points of its mesh's surface in the box the pads sweep as they close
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
from ..models.protocol import scene_arguments
from ..pipeline import object_cloud, scene_cloud
from ..robot.grippers import load_gripper
from ..sim.camera import orbit, render
from ..sim.cell import SHELF, TABLETOP, TOTE, build_cell, frame_points, object_poses, settle
from ..sim.pool import job_runner
from ..sim.procedural import KINDS, TABLE_KINDS, random_object
from ..sim.trials import TrialConfig, TrialRunner
from ..types import Observation
from .grasp_data import GraspDataConfig, label_object, view_pose

GENERATORS = ("graspnet", "graspnet_refined", "antipodal")
EVAL_KINDS = KINDS + TABLE_KINDS  # the procedural ones
SETTINGS = ("printer", "table", "bin", "shelf")
SURFACE_SAMPLES, MIN_BETWEEN = 2000, 20  # the object between the pads: 1 % of its surface in their sweep


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """scenes: held-out scene seeds per object, from ``seed``; candidates: grasps each generator proposes;
    tested: best collision-free ones tried per scene; margin: the filter's clearance, m (the simulated fingers
    match the pipeline's gripper model to about 1 mm at rest and the hand follows its moves within 2 mm; 6 mm
    was chosen when a compliant weld let it overshoot 10 mm); coverage_distance m,
    coverage_angle rad; known_views and known_grasps: the labelling that finds the object's known-good
    grasps; setting: "printer", "table", "bin" or "shelf" (the module docstring); clutter: (low, high) other
    objects around the target on the table, in the bin or on the shelf, drawn uniformly; seat_depth: the
    learned generator's ``GraspNetConfig.seat_depth`` (None: off, its default)."""

    scenes: int = 10
    seed: int = 900_000
    candidates: int = 1000
    tested: int = 20
    margin: float = 0.006
    coverage_distance: float = 0.02
    coverage_angle: float = math.radians(30.0)
    known_views: int = 8
    known_grasps: int = 400
    setting: str = "printer"
    clutter: tuple[int, int] = (2, 6)
    seat_depth: float | str | None = None

    def __post_init__(self):
        if self.setting not in SETTINGS:
            raise ValueError(f"setting: expected one of {list(SETTINGS)}, got {self.setting!r}")
        if not 0 <= self.clutter[0] <= self.clutter[1]:
            raise ValueError(f"clutter: expected 0 <= low <= high, got {self.clutter}")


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


def _generators(gripper, names, candidates: int, weights, seat_depth=None):
    from ..models.graspnet import GraspNetGenerator, load_weights

    out = {}
    model = load_weights(weights) if any(n.startswith("graspnet") for n in names) else None
    for name in names:
        if name == "antipodal":
            out[name] = AntipodalGenerator(gripper, AntipodalConfig(num_candidates=candidates))
        elif name in ("graspnet", "graspnet_refined"):
            steps = GraspNetConfig().refine_steps if name == "graspnet_refined" else 0
            config = GraspNetConfig(num_candidates=candidates, refine_steps=steps, seat_depth=seat_depth)
            out[name] = GraspNetGenerator(gripper, config, model)
        else:
            raise ValueError(f"generators: expected names from {list(GENERATORS)}, got {name!r}")
    return out


def _scene(obj, scene_seed: int, config: EvalConfig, gripper):
    """The settled cell of one scene (see the module docstring), its rng after the draws, T_world_object and
    the view's T_world_camera."""
    rng = np.random.default_rng(scene_seed)
    table, tote, shelf = config.setting in ("table", "bin", "shelf"), config.setting == "bin", config.setting == "shelf"
    others = [random_object(rng, EVAL_KINDS[rng.integers(len(EVAL_KINDS))], size_range=(0.04, 0.12),
                            name=f"clutter{k}")
              for k in range(rng.integers(config.clutter[0], config.clutter[1] + 1))] if table else []
    support = TOTE if tote else SHELF if shelf else TABLETOP if table else None
    cell = build_cell([obj, *others], support, seed=scene_seed, free_gripper=gripper, frame=not table)
    settle(cell)
    T_world_object = object_poses(cell)[0]
    target = obj.mesh.vertices.mean(axis=0) @ T_world_object[:3, :3].T + T_world_object[:3, 3]
    T_wc = view_pose(rng, target, printer=False, table=True, tote=tote, shelf=shelf) if table else \
        _front_camera(rng, target)
    return cell, rng, T_world_object, T_wc


def evaluate_scene(obj, scene_seed: int, known: np.ndarray, names, config: EvalConfig, weights=None) -> dict:
    """One scene of the ``SimObject`` ``obj`` for every generator of ``names``: {name: record} with the
    tested grasps' outcomes, the coverage curve, the candidate counts, how many have the object between the
    pads."""
    gripper = load_gripper()
    pipeline = PipelineConfig(seed=scene_seed)
    cell, rng, T_world_object, T_wc = _scene(obj, scene_seed, config, gripper)
    rgbd = render(cell, T_wc, noise=True, rng=rng)
    mask = rgbd.segmentation == 0
    obs = Observation(rgbd.rgb, rgbd.depth, rgbd.K, mask)
    points, inliers, normals = object_cloud(obs, pipeline)
    scene_points = scene_cloud(obs, pipeline)
    if config.setting == "printer":
        fixtures = (frame_points(cell) - T_wc[:3, 3]) @ T_wc[:3, :3]  # the printer's CAD, camera frame
        scene_points = np.concatenate([scene_points, fixtures])
    up = T_wc[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    support = np.array([*up, T_wc[2, 3] - cell.printer.bed_top])  # camera frame: n . p + d > 0 above the bed
    hull = gripper.hull_vertices()
    runner = TrialRunner(cell, config=TrialConfig())
    known_world = T_world_object @ known
    surface = obj.mesh.sample(SURFACE_SAMPLES, seed=scene_seed) @ T_world_object[:3, :3].T + T_world_object[:3, 3]
    depth = float(np.asarray(gripper.finger_offset(np.array([gripper.max_width])))[0, 2])
    records = {}
    for name, generator in _generators(gripper, names, config.candidates, weights, config.seat_depth).items():
        # a model that sees the scene gets it for "graspnet" too (whose refine_steps = 0: no refinement)
        kwargs = scene_arguments(generator, scene_points, support)
        grasps = generator(jax.random.key(scene_seed), points, inliers, normals, up, **kwargs)
        poses, widths = np.asarray(grasps.poses, np.float64), np.asarray(grasps.widths, np.float64)
        valid = np.asarray(grasps.valid) & bool(mask.sum() >= 50)
        free = valid.copy()
        for back in np.linspace(0.0, runner.config.pregrasp_distance, pipeline.collision.approach_checks + 1):
            P = poses.copy()
            P[:, :3, 3] -= back * poses[:, :3, 2]
            free[free] &= ~check_collisions(P[free], scene_points, gripper, widths[free], config.margin, "jax")
            free[free] &= ~np.asarray(plane_collisions(P[free], widths[free], *hull, gripper.sdf(), support,
                                                       config.margin))
        key = np.asarray(grasps.ranking_key())  # the pipeline's order: the sampler's priority, else the score
        order = np.flatnonzero(free)[np.argsort(-key[free], kind="stable")][: config.tested]
        T_world = T_wc @ poses[order]
        results = [runner.run(T, w) for T, w in zip(T_world, widths[order], strict=True)]
        held = np.array([r.success for r in results], bool)
        between = [len(gripper.in_pad_sweep(T, w, surface)) >= MIN_BETWEEN
                   for T, w in zip(T_world, widths[order], strict=True)]
        records[name] = dict(held=held.tolist(), reasons=[r.reason for r in results], between=between,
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
            between = [b for r in rows for b in r["between"]]
            out.setdefault(name, {})[obj] = dict(
                top1=top1 / len(rows), top1_ci=wilson(top1, len(rows)),
                top10=float(np.mean(top10)) if top10 else 0.0, top10_ci=wilson(int(np.sum(top10)), len(top10)),
                coverage=float(np.mean([r["coverage"][-1] if r["coverage"] else 0.0 for r in rows])),
                coverage_auc=float(np.mean([curve_area(r["held"], r["coverage"]) for r in rows])),
                collision_free=free / max(valid, 1), between=float(np.mean(between)) if between else 0.0,
                between_ci=wilson(int(np.sum(between)), len(between)), trials=trials, scenes=len(rows))
    return out


def _scene_job(job):
    return job[0], evaluate_scene(*job[1:])


def _known_job(job):
    obj, seed, config = job
    return known_good_grasps(obj, seed, config)


def held_out_objects(count: int, seed: int) -> dict:
    """``{name: SimObject}``: ``count`` procedural objects of every kind (``procedural.KINDS`` and
    ``TABLE_KINDS``, in turn), 4-12 cm, drawn from seeds ``seed``.. (``make-grasp-data`` draws its objects from
    its own seeds: keep these apart, as the default 900 000 is), named ``<kind>_<seed>``."""
    objects = {}
    for k in range(count):
        kind = EVAL_KINDS[k % len(EVAL_KINDS)]
        objects[f"{kind}_{seed + k}"] = random_object(np.random.default_rng(seed + k), kind, (0.04, 0.12),
                                                      name=f"{kind}_{seed + k}")
    return objects


def held_out_meshes(count: int, seed: int) -> dict:
    """``{name: SimObject}``: ``count`` of the mesh library's held-out objects (``mesh_library``: never in
    ``make-grasp-data --kinds mesh``), every tenth of them in turn, 4-12 cm, drawn from seeds ``seed``..,
    named ``mesh_<index>``."""
    from ..sim.mesh_library import library_indices, library_object

    held = library_indices(held_out=True)
    if not 0 < count <= len(held):
        raise ValueError(f"library: expected 1..{len(held)} held-out meshes, got {count}")
    picked = held[np.linspace(0, len(held), count, endpoint=False).astype(int)]
    objects = [library_object(np.random.default_rng(seed + k), (0.04, 0.12), index=int(i))
               for k, i in enumerate(picked)]
    return {obj.name: obj for obj in objects}


def evaluate_generators(objects: dict, names=GENERATORS, config: EvalConfig | None = None, weights=None,
                        workers: int = 1, progress=None, ray: str | None = None) -> tuple[dict, dict]:
    """Every generator of ``names`` on every ``SimObject`` of ``objects`` ({name: object}: ``load_object`` of
    a mesh, ``held_out_objects``) (see the module docstring), on ``workers`` processes or a Ray cluster's tasks
    (``ray``, ``pool.job_runner``). Returns ``(summary, scenes)``: {generator:
    {object name: metrics}} and {object name: [per-scene records]}."""
    config = config or EvalConfig()
    stems, objects = list(objects), list(objects.values())
    scenes: dict = {}
    with job_runner(workers, ray=ray) as run:
        known = list(run(_known_job, [(obj, config.seed - 1 - k, config) for k, obj in enumerate(objects)]))
        if progress:
            progress("known-good grasps: " + ", ".join(f"{s} {len(v)}" for s, v in zip(stems, known, strict=True)))
        jobs = [(stem, obj, config.seed + s, good, tuple(names), config, weights)
                for stem, obj, good in zip(stems, objects, known, strict=True) for s in range(config.scenes)]
        for k, (stem, records) in enumerate(run(_scene_job, jobs), start=1):
            scenes.setdefault(stem, []).append(records)
            if progress:
                progress(f"{stem} scene {len(scenes[stem])}/{config.scenes} ({k}/{len(jobs)}): "
                         + ", ".join(f"{n} {sum(r['held'][:1])}/{len(r['held'][:1])}" for n, r in records.items()))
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
