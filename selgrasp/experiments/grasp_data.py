"""Training data for the learned grasp generator: procedural objects, their views and labelled grasps.

For each object (``selgrasp.sim.procedural``, drawn from the object's seed): a cell with the bed and the free
gripper (no printer frame: the object is seen and grasped from every side), the object dropped and settled;
``views`` single-view observations as the pipeline sees them (camera at 0.3-0.5 m, 25-65 degrees above the
bed, any azimuth, any roll about the optical axis; D435 noise, its edges, holes and ripple drawn per view; the
simulator's mask; stages 4-6 of the pipeline: back-projection, outlier removal) kept as ``points`` of ``POINTS``
inliers. Candidate grasps: the antipodal sampler's on every view (the pipeline's stage 9) and random ones aimed
at the object, then hard examples: copies of the grasps that held, turned ~10 degrees about the pads' centre
and shifted ~1 cm (near misses and near hits). Each is first screened against the bed plane (``kernels.plane``;
a grasp into the bed is first made up to 2 cm shallower): hits are labelled "hit the printer" without a trial;
the rest, ``grasps`` per object, by free-floating trials (``TrialRunner``).

One shard per object, ``DIR/object_<seed>.npz``:
  points          (V, POINTS, 3) float16, camera frame of each view, m
  scene_points    (V, SCENE_POINTS, 3) float16, the scene around the target in each view (the bed or table,
                  the neighbours, the target), camera frame, m
  T_world_camera  (V, 4, 4) float32
  T_world_grasp   (G, 4, 4) float32 (grasp frame at the gripper base, +z approach, +x closing)
  T_world_object  (4, 4) float32, the settled object's mesh frame
  widths          (G,) float32 m;  source (G,) int8: 0 antipodal, 1 perturbed, 2 random
  success         (G,) bool;       reason (G,) int8, index into ``REASONS``
  screened        (G,) bool: labelled by the bed-plane screen, not by a trial
  kind, size, seed, clutter        the object's kind, largest extent (m), seed and how many others lay around it
  bin             () bool: in a tote (``GraspDataConfig.bin``); shelf () bool: on a shelf (``.shelf``)
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import jax
import numpy as np
from scipy.spatial.transform import Rotation

from ..config import PipelineConfig
from ..kernels.backproject import backproject
from ..kernels.collision import check_collisions
from ..kernels.plane import plane_clearance
from ..models.antipodal import AntipodalGenerator
from ..models.graspnet.model import SCENE_RADIUS
from ..pipeline import object_cloud
from ..pipeline.motion import entry_offsets, reachability
from ..robot.grippers import load_gripper
from ..robot.mount import HandEyeMount
from ..run_folders import locking
from ..sim.camera import DepthNoise, orbit, render
from ..sim.cell import SHELF, TABLETOP, TOTE, build_cell, default_robot_base, frame_points, object_poses, settle
from ..sim.objects import SimObject
from ..sim.outcomes import TRIAL_OUTCOMES, Outcome
from ..sim.pool import job_runner
from ..sim.procedural import ALL_KINDS, random_object
from ..sim.trials import TrialConfig, TrialRunner
from ..transforms import invert_rigid
from ..types import Observation
from .demo import bed_in_base, cell_config, viewing_poses

POINTS = 1024
# PRINTER_DATA (``GraspDataConfig.printer``): the object on the bed inside the printer's frame and enclosure, as in
# the demo's cell; views from the open front (azimuth within FRONT_AZIMUTH deg of -x, FRONT_ELEVATION deg above
# level); random grasps in through the front (FRONT_DESCENT deg below level); trials lift PRINTER_LIFT m (the
# gantry is 0.25 m above the bed); a hand that meets the frame at the pre-grasp or on the way in fails them.
# Grasps the demo's arm could not reach there (``_ArmReach``) are labelled "unreachable" without a trial.
FRONT_AZIMUTH, FRONT_ELEVATION, FRONT_DESCENT, PRINTER_LIFT = 35.0, (15.0, 40.0), (10.0, 60.0), 0.03
# A shelf (``GraspDataConfig.shelf``, ``cell.SHELF``): seen and grasped from its open front as the printer is, but
# from lower (SHELF_ELEVATION deg above level: under its board), with no arm; trials lift PRINTER_LIFT m
SHELF_ELEVATION = (5.0, 25.0)
HAND_STEPS = 3  # hand poses checked between the entry and the pre-grasp
LIFT_GAP, MAX_LIFT = 0.003, 0.02  # m: grasps into the bed are moved back along the approach (see _Labeller)
TABLE_DISTANCE = (0.35, 1.0)  # m: cameras over a cluttered table, a wrist's or a fixed one's
SCENE_POINTS = 1024  # scene points kept per view, within graspnet's SCENE_RADIUS of the target's centroid
REASONS = TRIAL_OUTCOMES  # the shards' reason: an index into this


@dataclasses.dataclass(frozen=True)
class GraspDataConfig:
    """views: observations per object; grasps: trials per object, of which ``perturbed`` and ``random`` are
    fractions (the rest antipodal); position_noise m and angle_noise rad of the perturbed copies; printer:
    the object inside the printer (``PRINTER_DATA``) instead of on a frameless bed; depth_noise: "random" (each
    view's drawn by ``camera.DepthNoise.random``: edges dropped or flying, holes, ripple, as real frames vary) or
    "d435" (the SDK's default: edges dropped); clutter: (low, high), how many other procedural objects (any kind,
    4-12 cm) are dropped with the target, drawn uniformly; with any, the bed is a 60 cm table slab
    (``cell.TABLETOP``) seen from a wrist's or a fixed camera's 0.35-1.0 m, and the trials meet the neighbours;
    kinds: the procedural kinds the target and its neighbours are drawn from (None: ``procedural.KINDS``, as the
    shipped weights' data; add ``procedural.TABLE_KINDS`` for tubes, mugs, bowls, plates and bananas, "mesh" for
    the installed mesh library's objects, ``mesh_library``); bin: the
    target and its neighbours in a 40 cm tote with 12 cm walls (``cell.TOTE``) instead, seen from 50-85 degrees
    down (over the walls), the trials meeting the walls too; shelf: on a shelf's 40 cm compartment (walls at the
    back and sides, a board 30 cm over it: ``cell.SHELF``), seen and grasped from its open front."""

    views: int = 4
    grasps: int = 160
    perturbed: float = 0.35
    random: float = 0.15
    position_noise: float = 0.01
    angle_noise: float = np.radians(10.0)
    printer: bool = False  # the printer's frame and enclosure around the bed (``PRINTER_DATA``)
    depth_noise: str = "random"
    clutter: tuple[int, int] = (0, 0)
    kinds: tuple[str, ...] | None = None
    bin: bool = False
    shelf: bool = False

    def __post_init__(self):
        unknown = set(self.kinds or ()) - set(ALL_KINDS)
        if unknown or self.kinds == ():
            raise ValueError(f"kinds: expected some of {list(ALL_KINDS)}, got {self.kinds}")
        if self.depth_noise not in ("random", "d435"):
            raise ValueError(f"depth_noise: expected 'random' or 'd435', got {self.depth_noise!r}")
        low, high = self.clutter
        if not 0 <= low <= high or (high and self.printer):
            raise ValueError(f"clutter: expected 0 <= low <= high, and (0, 0) inside the printer, got {self.clutter}")
        if self.bin + self.printer + self.shelf > 1:
            raise ValueError(f"setting: one of printer, bin and shelf, got printer={self.printer}, bin={self.bin}, "
                             f"shelf={self.shelf}")


def view_pose(rng: np.random.Generator, target: np.ndarray, printer: bool, table: bool = False,
              tote: bool = False, shelf: bool = False) -> np.ndarray:
    """A training view's T_world_camera looking at ``target (3,)`` (world, m): from the printer's open front or a
    shelf's (``shelf``: lower, under its board), 0.3-0.5 m, whatever ``table`` says; over a cluttered table
    (``table``: ``TABLE_DISTANCE``, 25-75 degrees down), into a tote (``tote``: the same distances, 50-85 degrees
    down) or over a frameless bed (0.3-0.5 m), rolled at random."""
    distance = (0.3, 0.5)
    if printer or shelf:  # from the open front (-x), as the wrist camera looks in
        spread = np.radians(FRONT_AZIMUTH)
        azimuth = np.pi + rng.uniform(-spread, spread)
        elevation = np.radians(rng.uniform(*SHELF_ELEVATION if shelf else FRONT_ELEVATION))
    else:
        low, high = (50, 85) if tote else (25, 75) if table else (25, 65)
        azimuth, elevation = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(low, high))
        distance = TABLE_DISTANCE if table or tote else distance
    T = orbit(target, azimuth, elevation, rng.uniform(*distance))
    roll = np.eye(4)
    roll[:3, :3] = Rotation.from_euler("z", rng.uniform(0, 2 * np.pi)).as_matrix()
    return T @ roll


def _random_grasps(rng, surface: np.ndarray, count: int, pad_depth: float, printer: bool) -> np.ndarray:
    """Grasps whose pads' centre sits on a random surface point with random approach and closing axes, the
    approach pointing down (from below, the hand would be in the bed); in the printer, in through its open
    front: within ``FRONT_AZIMUTH`` of +x and ``FRONT_DESCENT`` below level."""
    R = Rotation.random(count, random_state=rng).as_matrix()
    R[R[:, 2, 2] > 0] *= np.array([-1.0, 1.0, -1.0])  # turned half about the grasp's y axis
    if printer:
        azimuth = np.radians(rng.uniform(-FRONT_AZIMUTH, FRONT_AZIMUTH, count))
        descent = np.radians(rng.uniform(*FRONT_DESCENT, count))
        z = np.column_stack([np.cos(descent) * np.cos(azimuth), np.cos(descent) * np.sin(azimuth), -np.sin(descent)])
        x = np.cross(z, rng.normal(size=(count, 3)))  # a random closing axis perpendicular to the approach
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        R = np.stack([x, np.cross(z, x), z], axis=-1)
    T = np.tile(np.eye(4), (count, 1, 1))
    T[:, :3, :3] = R
    centre = surface[rng.integers(len(surface), size=count)] + rng.normal(0, 0.005, (count, 3))
    T[:, :3, 3] = centre - pad_depth * R[:, :, 2]
    return T


def _perturb(rng, T: np.ndarray, cfg: GraspDataConfig, pad_depth: float) -> np.ndarray:
    """``T`` turned about the point between the pads (``pad_depth`` m along the approach) and shifted."""
    out = T.copy()
    turn = Rotation.from_rotvec(rng.normal(0, cfg.angle_noise, (len(T), 3))).as_matrix()
    centre = T[:, :3, 3] + pad_depth * T[:, :3, 2]
    out[:, :3, :3] = turn @ T[:, :3, :3]
    out[:, :3, 3] = centre - pad_depth * out[:, :3, 2] + rng.normal(0, cfg.position_noise, (len(T), 3))
    return out


def make_object_data(seed: int, config: GraspDataConfig | None = None) -> dict:
    """The shard of the object drawn from ``seed`` (see the module docstring), as a dict of arrays."""
    cfg = config or GraspDataConfig()
    rng = np.random.default_rng(seed)
    def kind():
        return None if cfg.kinds is None else cfg.kinds[rng.integers(len(cfg.kinds))]

    target = random_object(rng, kind())
    others = [random_object(rng, kind(), size_range=(0.04, 0.12), name=f"clutter{k}")
              for k in range(rng.integers(cfg.clutter[0], cfg.clutter[1] + 1))]
    return label_object(target, seed, cfg, rng, others)


def label_object(obj: SimObject, seed: int, config: GraspDataConfig | None = None,
                 rng: np.random.Generator | None = None, others=()) -> dict:
    """Views and labelled grasps of ``obj`` dropped on the bed of a frameless cell (``config.printer``: inside
    the printer; with ``others``, SimObjects, on a table slab among them) from ``seed`` (the module docstring's
    recipe; ``rng`` draws the views and grasps, default one from ``seed``), as a shard's dict."""
    cfg = config or GraspDataConfig()
    rng = rng if rng is not None else np.random.default_rng(seed)
    gripper = load_gripper()
    support = TOTE if cfg.bin else SHELF if cfg.shelf else TABLETOP if others else None
    cell = build_cell([obj, *others], support, seed=seed, free_gripper=gripper, frame=cfg.printer)
    settle(cell)
    T_obj = object_poses(cell)[0]
    surface = obj.mesh.sample(2000, seed=seed) @ T_obj[:3, :3].T + T_obj[:3, 3]
    target = surface.mean(axis=0)
    pipeline = PipelineConfig()
    generator = AntipodalGenerator(gripper, pipeline.generator)
    up = np.array([0.0, 0.0, 1.0])
    views, scenes, cameras, candidates = [], [], [], []
    for v in range(cfg.views * 3):  # views where the object is seen too little are drawn again
        if len(views) == cfg.views:
            break
        T_wc = view_pose(rng, target, cfg.printer, table=bool(others), tote=cfg.bin, shelf=cfg.shelf)
        rgbd = render(cell, T_wc, noise=DepthNoise.random(rng) if cfg.depth_noise == "random" else True, rng=rng)
        mask = rgbd.segmentation == 0
        if mask.sum() < 50:
            continue
        points, inliers, normals = (np.asarray(a) for a in object_cloud(
            Observation(rgbd.rgb, rgbd.depth, rgbd.K, mask), pipeline))
        if inliers.sum() < 50:
            continue
        keep = rng.choice(np.flatnonzero(inliers), POINTS, replace=inliers.sum() < POINTS)
        views.append(points[keep])
        scenes.append(_scene_near(rng, rgbd, points[inliers].mean(axis=0)))
        cameras.append(T_wc)
        grasps = generator(jax.random.key(seed * 100 + v), points, inliers, normals, T_wc[:3, :3].T @ up)
        ok = np.flatnonzero(np.asarray(grasps.valid))
        poses = T_wc @ np.asarray(grasps.poses)[ok]
        candidates.append((poses, np.asarray(grasps.widths)[ok], np.asarray(grasps.scores)[ok]))
    if not views:
        raise Unseen(f"seed {seed}: the object was seen from none of {cfg.views * 3} camera poses")
    antipodal = (np.concatenate([c[0] for c in candidates]), np.concatenate([c[1] for c in candidates]))
    front = cfg.printer or cfg.shelf  # seen, grasped and lifted as in the printer
    runner = TrialRunner(cell, config=TrialConfig(lift_height=PRINTER_LIFT) if front else None)
    reach = _ArmReach(cell, gripper) if cfg.printer else None
    labeller = _Labeller(runner, gripper, cell.printer.bed_top, reach)
    pad_depth = float(np.asarray(gripper.finger_offset(np.array([gripper.max_width])))[0, 2])
    n_perturbed = int(round(cfg.perturbed * cfg.grasps))
    n_random = int(round(cfg.random * cfg.grasps))
    n_antipodal = cfg.grasps - n_perturbed - n_random
    order = rng.permutation(len(antipodal[0]))
    labeller.add(antipodal[0][order], antipodal[1][order], 0, n_antipodal)
    random_poses = _random_grasps(rng, surface, 4 * n_random, pad_depth, front)
    labeller.add(random_poses, np.full(len(random_poses), gripper.max_width), 2, n_random)
    held = labeller.held()
    parents = held if held.size else labeller.tried()
    budget = cfg.grasps - labeller.trials  # n_perturbed, or more where too few others were tried
    if parents.size and budget > 0:  # hard examples: near misses and near hits of the grasps that held
        pick = rng.choice(parents, 2 * budget)
        poses, widths = np.stack(labeller.poses)[pick], np.array(labeller.widths)[pick]
        labeller.add(_perturb(rng, poses, cfg, pad_depth), widths, 1, budget)
    shard = labeller.arrays()
    return dict(points=np.stack(views).astype(np.float16), scene_points=np.stack(scenes).astype(np.float16),
                T_world_camera=np.stack(cameras).astype(np.float32), T_world_object=T_obj.astype(np.float32),
                **shard, kind=np.array(obj.name), size=np.float32(np.ptp(surface, 0).max()), seed=np.int64(seed),
                clutter=np.int64(len(others)), bin=np.bool_(cfg.bin), shelf=np.bool_(cfg.shelf))


def _scene_near(rng, rgbd, centre: np.ndarray) -> np.ndarray:
    """``(SCENE_POINTS, 3)`` camera-frame points of ``rgbd`` (the target's too, as the pipeline's scene cloud
    has them) within ``SCENE_RADIUS`` of ``centre`` (drawn with replacement where fewer; the centre itself where
    none)."""
    points, valid = (np.asarray(a) for a in backproject(rgbd.depth, rgbd.K))
    near = np.flatnonzero(valid & (np.linalg.norm(points - centre, axis=1) < SCENE_RADIUS))
    if not len(near):
        return np.tile(centre, (SCENE_POINTS, 1))
    return points[rng.choice(near, SCENE_POINTS, replace=len(near) < SCENE_POINTS)]


class _ArmReach:
    """In the printer: can the demo's UR5 (``demo``: its base, the default hand-eye mount, its cell
    configuration) take the open hand to a grasp as the demo does? The planner's own test
    (``pipeline.motion.reachability``: IK at the entry, pre-grasp, grasp and lift on the branch the path keeps,
    from the demo's first view of the bed's centre; the arm ``collision.arm_margin`` clear of the printer's
    frame, its CAD points, and above ``robot.min_link_height``), and the hand clear of the frame at the entry,
    the pre-grasp and ``HAND_STEPS`` poses on the straight line between."""

    def __init__(self, cell, gripper):
        self.gripper, self.mount, T_world_base = gripper, HandEyeMount(), default_robot_base()
        self.frame = frame_points(cell).astype(np.float32)
        self.T_base_world = invert_rigid(T_world_base)
        self.config = cell_config("antipodal", bed_in_base(cell, T_world_base))
        _, self.q_view = next(viewing_poses(np.array([0.0, 0.0, cell.printer.bed_top]), T_world_base, self.mount))

    def __call__(self, T_world_grasp: np.ndarray) -> np.ndarray:
        """``(G,)`` bool for ``T_world_grasp (G, 4, 4)``."""
        r = self.config.robot
        reach = reachability(T_world_grasp, self.T_base_world, self.q_view, self.mount, self.config, self.frame,
                             np.ones(len(T_world_grasp), bool))
        pre = T_world_grasp.copy()
        pre[:, :3, 3] -= r.pregrasp_distance * T_world_grasp[:, :3, 2]
        entry = pre.copy()  # the offsets are in the base frame
        entry[:, :3, 3] += entry_offsets(self.T_base_world, T_world_grasp, r.entry_distance) @ self.T_base_world[:3, :3]
        path = np.concatenate([entry + s * (pre - entry) for s in np.linspace(0.0, 1.0, HAND_STEPS + 2)])  # same R
        hit = np.asarray(check_collisions(path.astype(np.float32), self.frame, self.gripper, None, 0.0))
        return reach.reachable() & ~hit.reshape(HAND_STEPS + 2, -1).any(axis=0)


class _Labeller:
    """Collects labelled grasps. Each batch is first screened against the bed plane: a grasp whose open hand
    reaches into the bed is moved back along its approach, by at most ``MAX_LIFT``, to ``LIFT_GAP`` above it
    (the shallower grasp of a flat object); one still in the bed at the grasp or at the pre-grasp (the approach
    is a straight line: its lowest point is at one end) is labelled "hit the printer" without a trial. Trials
    label the rest, up to a budget per batch. Screened grasps are kept, as many as were tried, as cheap
    negatives."""

    def __init__(self, runner: TrialRunner, gripper, bed_top: float, reach: _ArmReach | None = None):
        self.runner, self.gripper, self.reach = runner, gripper, reach
        self.hull, self.bed = gripper.hull_vertices(), np.array([0.0, 0.0, 1.0, -bed_top])
        self.poses, self.widths, self.source, self.screened, self.reason = [], [], [], [], []
        self.trials = 0

    def _clearance(self, poses, widths) -> np.ndarray:
        return np.asarray(plane_clearance(poses, widths, *self.hull, self.gripper.sdf(), self.bed))

    def _screen(self, poses, widths) -> tuple[np.ndarray, np.ndarray]:
        """``(poses, below)``: the poses, those too deep lifted, and whether each is still in the bed."""
        poses = poses.copy()
        down = -poses[:, 2, 2]  # how much the approach points down
        lift = (LIFT_GAP - self._clearance(poses, widths)) / np.maximum(down, 1e-9)
        lifted = (lift > 0) & (lift <= MAX_LIFT) & (down > 0.3)
        poses[lifted, :3, 3] -= lift[lifted, None] * poses[lifted, :3, 2]
        pre = poses.copy()
        pre[:, :3, 3] -= self.runner.config.pregrasp_distance * poses[:, :3, 2]
        return poses, (self._clearance(poses, widths) < 0) | (self._clearance(pre, widths) < 0)

    def add(self, poses: np.ndarray, widths: np.ndarray, source: int, budget: int) -> None:
        if not len(poses) or budget <= 0:
            return
        poses, below = self._screen(poses, widths)
        unreachable = ~below & ~self.reach(poses) if self.reach else np.zeros_like(below)
        tried = np.flatnonzero(~below & ~unreachable)[:budget]
        screened = np.flatnonzero(below | unreachable)[: max(len(tried), 1)]
        for k in tried:
            self._append(poses[k], widths[k], source, False, self.runner.run(poses[k], widths[k]).reason)
        for k in screened:
            self._append(poses[k], widths[k], source, True,
                         Outcome.UNREACHABLE if unreachable[k] else Outcome.HIT_THE_PRINTER)
        self.trials += len(tried)

    def _append(self, pose, width, source, screened, reason) -> None:
        self.poses.append(pose)
        self.widths.append(width)
        self.source.append(source)
        self.screened.append(screened)
        self.reason.append(REASONS.index(reason))

    def held(self) -> np.ndarray:
        return np.flatnonzero(np.array(self.reason) == REASONS.index(Outcome.HELD))

    def tried(self) -> np.ndarray:
        return np.flatnonzero(~np.array(self.screened, bool))

    def arrays(self) -> dict:
        reason = np.array(self.reason, np.int8)
        return dict(T_world_grasp=np.stack(self.poses).astype(np.float32),
                    widths=np.array(self.widths, np.float32), source=np.array(self.source, np.int8),
                    screened=np.array(self.screened, bool), success=reason == REASONS.index(Outcome.HELD),
                    reason=reason)


class Unseen(RuntimeError):
    """The object could not be seen from any camera pose drawn (in clutter, its neighbours can hide it)."""


def _object_job(job) -> tuple[int, dict | str]:
    """``(seed, the shard's arrays)``, or ``(seed, why it has none)`` for an object no camera sees."""
    seed, config = job
    try:
        return seed, make_object_data(seed, config)
    except Unseen as err:
        return seed, str(err)


def _write_shard(out: Path, seed: int, data: dict | str) -> tuple[int, int]:
    """Write what ``_object_job`` made (here, in the one process that writes: a worker run again after a
    failure writes nothing twice); returns (held, labelled)."""
    if isinstance(data, str):  # no shard; the note keeps a resumed run from drawing it again
        (out / f"object_{seed:06d}.unseen").write_text(f"{data}\n")
        return 0, 0
    partial = out / f".object_{seed:06d}.{os.getpid()}.partial.npz"  # a killed run leaves no cut shard
    np.savez_compressed(partial, **data)
    os.replace(partial, out / f"object_{seed:06d}.npz")
    return int(data["success"].sum()), len(data["success"])


@locking("out", "make-grasp-data")
def make_grasp_data(out, objects: int, seed: int = 0, config: GraspDataConfig | None = None, workers: int = 1,
                    progress=None, ray: str | None = None) -> dict:
    """Write the shards of ``objects`` objects (seeds ``seed`` .. ``seed + objects - 1``) under ``out``, by
    ``workers`` processes, or by the tasks of a Ray cluster (``ray``: "local" or an address, ``pool.job_runner``;
    the shards come back to this process, which writes them); shards already there are kept (a run can be
    resumed). An object no camera pose sees
    (hidden by its neighbours) gets no shard but an ``object_<seed>.unseen`` note. Returns the summary also
    written to ``out/summary.json``: objects, grasps (labelled), trials (of them, the ones not screened),
    successes, unseen."""
    if objects < 1:
        raise ValueError(f"objects: expected >= 1, got {objects}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    config = config or GraspDataConfig()
    jobs = [(s, config) for s in range(seed, seed + objects)
            if not any((out / f"object_{s:06d}.{end}").exists() for end in ("npz", "unseen"))]
    with job_runner(workers, ray=ray) as run:
        for k, (s, data) in enumerate(run(_object_job, jobs), start=1):
            good, total = _write_shard(out, s, data)
            if progress:
                progress(f"object {s}: {good}/{total} held ({k}/{len(jobs)})")
    shards = [np.load(path) for path in sorted(out.glob("object_*.npz"))]
    counts = [(len(d["success"]), (~d["screened"]).sum(), d["success"].sum()) for d in shards]
    grasps, trials, successes = np.sum(counts, axis=0) if counts else (0, 0, 0)
    summary = dict(objects=len(shards), grasps=int(grasps), trials=int(trials), successes=int(successes),
                   unseen=len(list(out.glob("object_*.unseen"))))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary
