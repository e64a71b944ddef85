"""Training on the shards of ``selgrasp make-grasp-data`` (``selgrasp.experiments.grasp_data``): arrays only.

Each step draws ``clouds`` observations; for each, ``positives`` of its object's held grasps train the VAE
(symmetric control-point loss of the reconstruction + ``kl_weight`` x KL divergence) and ``evaluated`` of
its grasps, half held and half not where it has both, train the evaluator (binary cross-entropy; a failure
screened out by the bed plane is drawn ``screened_weight`` times as often as one a trial found). Grasps go
to the observation's canonical frame (``frames.canonical_frame``, support up-normal = world +z). A model with
a seat head learns, for the VAE's grasps, how deep past the cloud's nearest point between the fingers their
pads' centre lies (Huber loss, x ``seat_weight``), from the grasp moved by up to ``seat_shift`` m along its
approach (so that it learns the depth from what it sees, not from the VAE's pose); ``seat_only`` trains that
head alone on a model otherwise kept as it is. Clouds are
shuffled (a random FPS start) and jittered by 1 mm. Adam with a cosine schedule. Checkpoints (model and
optimiser state) go to ``checkpoints`` every ``checkpoint_every`` steps and a run resumes from the latest.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ...robot.gripper import GripperModel
from ...run_folders import locking
from .frames import PadGeometry, between_pads, canonical_frame, control_point_distance, control_points, pad_geometry
from .model import SCALE, GraspNet, ModelConfig, with_seat_head


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    steps: int = 20000
    clouds: int = 32
    positives: int = 8
    evaluated: int = 16
    learning_rate: float = 1e-3
    kl_weight: float = 0.01
    width_weight: float = 0.5
    screened_weight: float = 0.2
    validation: float = 0.05  # fraction of objects held out
    # the VAE learns only the held grasps approaching within this angle (rad) of the view's optical axis (the
    # wrist camera looks along the hand's approach, and stage 10 keeps grasps near it); pi: all of them
    vae_max_approach: float = math.pi
    seat_weight: float = 1.0
    seat_shift: float = 0.02  # m
    seat_only: bool = False  # train the seat head alone, every other array frozen (the proposals unchanged)
    checkpoint_every: int = 500
    seed: int = 0


@dataclasses.dataclass
class GraspDataset:
    """Observations and grasps, host arrays. clouds (C, P, 3) canonical units; cloud_object (C,) index of
    its object; T_canon_world (C, 4, 4) (m); view_axis (C, 3) the camera's optical axis, canonical frame;
    grasps (O, G, 4, 4) T_world_grasp; widths (O, G) m; success (O, G) bool; grasp_valid (O, G) bool (padding
    False); screened (O, G) bool (labelled by the bed-plane screen, no trial); objects: shard names; scenes
    (C, Q, 3) canonical units, each view's scene points around the object, or None (shards without them);
    cloud_weight (C,) how often each cloud is drawn, relative (None: every cloud alike)."""

    clouds: np.ndarray
    cloud_object: np.ndarray
    T_canon_world: np.ndarray
    view_axis: np.ndarray
    grasps: np.ndarray
    widths: np.ndarray
    success: np.ndarray
    grasp_valid: np.ndarray
    screened: np.ndarray
    objects: list
    scenes: np.ndarray | None = None
    cloud_weight: np.ndarray | None = None

    def subset(self, objects: np.ndarray) -> GraspDataset:
        keep = np.isin(self.cloud_object, objects)
        remap = np.full(len(self.objects), -1)
        remap[objects] = np.arange(len(objects))
        return GraspDataset(self.clouds[keep], remap[self.cloud_object[keep]], self.T_canon_world[keep],
                            self.view_axis[keep], self.grasps[objects], self.widths[objects], self.success[objects],
                            self.grasp_valid[objects], self.screened[objects], [self.objects[k] for k in objects],
                            None if self.scenes is None else self.scenes[keep],
                            None if self.cloud_weight is None else self.cloud_weight[keep])


def load_dataset(folders, folder_weights=None) -> GraspDataset:
    """Every ``object_*.npz`` shard in ``folders`` (a folder or a list of them: tables, totes, the printer);
    shards are named by their object's seed, so a name in two folders is an error, not a silent duplicate.
    ``folder_weights`` (one per folder, >= 0): each folder's share of the drawn clouds (None: every cloud
    alike, so a folder's share is its size)."""
    folders = [folders] if isinstance(folders, str | Path) else list(folders)
    if folder_weights is not None and (len(folder_weights) != len(folders) or min(folder_weights) < 0
                                       or not sum(folder_weights) > 0):
        raise ValueError(f"data weights: expected one weight >= 0 per folder ({len(folders)}), not all 0, got "
                         f"{list(folder_weights)}")
    paths, seen, folder_of = [], {}, []
    for k, folder in enumerate(folders):
        found = sorted(Path(folder).glob("object_*.npz"))
        if not found:
            raise FileNotFoundError(f"data: no object_*.npz shards in {folder} (make them with selgrasp "
                                    "make-grasp-data)")
        for path in found:
            if path.name in seen:
                raise ValueError(f"data: {path.name} is in both {seen[path.name]} and {folder}: give each "
                                 "make-grasp-data run its own --seed range")
            seen[path.name] = folder
        paths += found
        folder_of += [k] * len(found)
    shards = [dict(np.load(p)) for p in paths]
    G = max(len(s["success"]) for s in shards)
    clouds, owner, frames, axes, scenes = [], [], [], [], []
    with_scene = all("scene_points" in s for s in shards)
    grasps = np.tile(np.eye(4, dtype=np.float32), (len(shards), G, 1, 1))
    widths = np.zeros((len(shards), G), np.float32)
    success, valid, screened = (np.zeros((len(shards), G), bool) for _ in range(3))
    up = np.array([0.0, 0.0, 1.0])
    for o, s in enumerate(shards):
        n = len(s["success"])
        grasps[o, :n], widths[o, :n], success[o, :n], valid[o, :n] = (s["T_world_grasp"], s["widths"], s["success"],
                                                                     True)
        screened[o, :n] = s.get("screened", False)  # shards made before the screen have none
        views = s["scene_points"].astype(np.float64) if with_scene else [None] * len(s["points"])
        for points, T_wc, scene in zip(s["points"].astype(np.float64), s["T_world_camera"].astype(np.float64), views,
                                       strict=True):
            T_canon_camera = canonical_frame(points, np.ones(len(points), bool), T_wc[:3, :3].T @ up)
            clouds.append((points @ T_canon_camera[:3, :3].T + T_canon_camera[:3, 3]) / SCALE)
            if with_scene:
                scenes.append((scene @ T_canon_camera[:3, :3].T + T_canon_camera[:3, 3]) / SCALE)
            frames.append(T_canon_camera @ np.linalg.inv(T_wc))
            axes.append(T_canon_camera[:3, 2])  # the camera's +z in canonical coordinates
            owner.append(o)
    weight = None
    if folder_weights is not None:  # a cloud's weight: its folder's, shared among that folder's clouds
        cloud_folder = np.asarray(folder_of)[owner]
        weight = np.asarray(folder_weights, np.float64)[cloud_folder] / np.bincount(cloud_folder)[cloud_folder]
    return GraspDataset(np.stack(clouds).astype(np.float32), np.array(owner), np.stack(frames).astype(np.float32),
                        np.stack(axes).astype(np.float32), grasps, widths, success, valid, screened,
                        [p.stem for p in paths], np.stack(scenes).astype(np.float32) if with_scene else None,
                        weight)


def _draw(rng, data: GraspDataset, cfg: TrainConfig):
    """Host-side indices of one batch: clouds, their VAE grasps and evaluator grasps (with masks)."""
    if data.cloud_weight is None:
        clouds = rng.integers(len(data.clouds), size=cfg.clouds)
    else:
        clouds = rng.choice(len(data.clouds), size=cfg.clouds, p=data.cloud_weight / data.cloud_weight.sum())
    objects = data.cloud_object[clouds]
    good = data.success[objects] & data.grasp_valid[objects]  # (B, G)
    bad = ~data.success[objects] & data.grasp_valid[objects]
    approach = np.einsum("bj,bgj->bg", data.view_axis[clouds],
                         np.einsum("bij,bgj->bgi", data.T_canon_world[clouds, :3, :3], data.grasps[objects, :, :3, 2]))
    facing = good & (approach >= np.cos(cfg.vae_max_approach) - 1e-9)

    def pick(weights, count):
        weights = weights + 1e-12 * data.grasp_valid[objects]
        u = rng.random((len(clouds), count, 1))
        cdf = np.cumsum(weights, axis=1) / weights.sum(axis=1, keepdims=True)
        return np.minimum((u > cdf[:, None, :]).sum(-1), weights.shape[1] - 1)

    vae = pick(facing, cfg.positives)
    half = cfg.evaluated // 2
    has_both = good.any(1) & bad.any(1)
    positive = np.where(has_both[:, None], pick(good, half), pick(data.grasp_valid[objects], half))
    failures = bad * np.where(data.screened[objects], cfg.screened_weight, 1.0)
    negative = pick(np.where(has_both[:, None], failures, data.grasp_valid[objects]), half)
    evaluated = np.concatenate([positive, negative], 1)
    order = np.stack([rng.permutation(data.clouds.shape[1]) for _ in clouds])
    return dict(cloud=clouds, order=order, vae=vae, vae_mask=facing.any(1), evaluated=evaluated)


def _batch(data: GraspDataset, draw: dict, rng, max_width: float, scene_points: int = 0):
    """Arrays of one batch, in canonical frames; ``scene_points`` Q of each view's scene points, drawn."""
    c, o = draw["cloud"], data.cloud_object[draw["cloud"]]
    points = np.take_along_axis(data.clouds[c], draw["order"][:, :, None], 1)
    points = points + rng.normal(0, 0.001 / SCALE, points.shape).astype(np.float32)
    scene = np.zeros((len(c), scene_points, 3), np.float32)
    if scene_points:
        pick = np.stack([rng.choice(data.scenes.shape[1], scene_points, replace=data.scenes.shape[1] < scene_points)
                         for _ in c])
        scene = np.take_along_axis(data.scenes[c], pick[:, :, None], 1)
        scene = scene + rng.normal(0, 0.001 / SCALE, scene.shape).astype(np.float32)

    def grasps(index):
        T = np.einsum("bij,bgjk->bgik", data.T_canon_world[c], data.grasps[o[:, None], index])
        return (T[..., :3, :3], T[..., :3, 3] / SCALE, data.widths[o[:, None], index] / max_width,
                data.success[o[:, None], index])

    R, t, w, _ = grasps(draw["vae"])
    Re, te, we, label = grasps(draw["evaluated"])
    return dict(points=points, scene=scene, R=R, t=t, w=w, vae_mask=draw["vae_mask"].astype(np.float32), Re=Re,
                te=te, we=we, label=label.astype(np.float32))


def _seat_loss(model: GraspNet, features, points, R, t, w, pads: PadGeometry, key, cfg: TrainConfig):
    """Mean Huber loss (canonical units) of the seat head's depth for the grasps ``R (G, 3, 3), t (G, 3),
    w (G,)`` on ``points (P, 3)``, over those with points between their fingers (0 where none has)."""
    _, _, nearest, centre = between_pads(R, t, w, points, pads, SCALE)
    found = jnp.isfinite(nearest)
    target = jnp.where(found, centre - nearest, 0.0)
    shift = jax.random.uniform(key, (R.shape[0], 1), minval=-1.0, maxval=1.0) * cfg.seat_shift / SCALE
    depth = jax.vmap(model.seat_depth, in_axes=(None, 0, 0, 0))(features, R, t + shift * R[:, :, 2], w)
    return jnp.sum(optax.huber_loss(depth, target, delta=0.2) * found) / jnp.maximum(jnp.sum(found), 1.0)


def losses(model: GraspNet, batch: dict, key, control: jax.Array, cfg: TrainConfig, pads: PadGeometry | None = None):
    """``(total, parts)``: the VAE's control-point, width and KL terms, the evaluator's cross-entropy and, for a
    model with a seat head (then ``pads`` is the gripper's), the seat depth's loss, means over the batch
    (control points in canonical units)."""
    def one(points, scene, R, t, w, mask, Re, te, we, label, key):
        key, seat_key = jax.random.split(key)
        features = model.encode(points, scene)
        mean, log_var = jax.vmap(model.posterior, in_axes=(None, 0, 0, 0))(features, R, t, w)
        latent = mean + jnp.exp(0.5 * log_var) * jax.random.normal(key, mean.shape)
        R1, t1, w1 = jax.vmap(model.decode, in_axes=(None, 0))(features, latent)
        cp = control / SCALE
        points_true = jnp.einsum("gij,kj->gki", R, cp) + t[:, None, :]
        points_pred = jnp.einsum("gij,kj->gki", R1, cp) + t1[:, None, :]
        reconstruction = jnp.mean(jax.vmap(control_point_distance)(points_pred, points_true)) * mask
        width = jnp.mean(jnp.abs(w1 - w)) * mask
        kl = jnp.mean(-0.5 * jnp.sum(1 + log_var - mean ** 2 - jnp.exp(log_var), axis=-1)) * mask
        logits = jax.vmap(model.evaluate, in_axes=(None, 0, 0, 0))(features, Re, te, we)
        bce = jnp.mean(optax.sigmoid_binary_cross_entropy(logits, label))
        accuracy = jnp.mean((logits > 0) == (label > 0.5))
        seat = _seat_loss(model, features, points, R, t, w, pads, seat_key, cfg) * mask \
            if model.seat_head is not None else 0.0
        return reconstruction, width, kl, bce, accuracy, seat

    keys = jax.random.split(key, batch["points"].shape[0])
    rec, width, kl, bce, accuracy, seat = jax.vmap(one)(
        batch["points"], batch["scene"], batch["R"], batch["t"], batch["w"], batch["vae_mask"], batch["Re"],
        batch["te"], batch["we"], batch["label"], keys)
    n = jnp.maximum(jnp.sum(batch["vae_mask"]), 1.0)
    parts = dict(control_points=jnp.sum(rec) / n, width=jnp.sum(width) / n, kl=jnp.sum(kl) / n,
                 evaluator=jnp.mean(bce), accuracy=jnp.mean(accuracy))
    if model.seat_head is not None:
        parts["seat"] = jnp.sum(seat) / n
    total = parts["control_points"] + cfg.width_weight * parts["width"] + cfg.kl_weight * parts["kl"] \
        + parts["evaluator"] + cfg.seat_weight * parts.get("seat", 0.0)
    return total, parts


def _trained_arrays(model: GraspNet, cfg: TrainConfig):
    """The filter spec of the arrays training changes: every float array, or with ``cfg.seat_only`` the seat
    head's alone."""
    if not cfg.seat_only:
        return eqx.is_inexact_array
    if model.seat_head is None:
        raise ValueError("seat only: the model has no seat head to train (ask for one: --seat-head)")
    spec = jax.tree_util.tree_map(lambda _: False, model)
    return eqx.tree_at(lambda m: m.seat_head, spec, jax.tree_util.tree_map(eqx.is_inexact_array, model.seat_head))


def _optimizer(cfg: TrainConfig):
    schedule = optax.warmup_cosine_decay_schedule(0.0, cfg.learning_rate, min(500, cfg.steps // 10 + 1), cfg.steps)
    return optax.chain(optax.clip_by_global_norm(1.0), optax.adam(schedule))


@locking("checkpoints", "train-generator")
def train(data_folders, gripper: GripperModel, checkpoints, cfg: TrainConfig | None = None,
          model_config: ModelConfig | None = None, progress=None, max_seconds: float | None = None,
          init: GraspNet | None = None, folder_weights=None):
    """Fit a ``GraspNet`` to the shards in ``data_folders`` (one or a list); resumes from the latest checkpoint under
    ``checkpoints``, else starts from ``init`` (a model to fine-tune; its config is used, with a fresh seat head
    added when ``model_config.seat_head`` asks for one) or from scratch.
    ``folder_weights``: each folder's share of the drawn clouds (``load_dataset``). Stops after ``cfg.steps``
    steps or ``max_seconds`` (then checkpoints). Returns ``(model, log)``:
    log = {"train": [rows], "validation": [rows]} (step, seconds and the loss parts)."""
    cfg = cfg or TrainConfig()
    if init is not None and model_config is not None and model_config.seat_head:
        init = with_seat_head(init, jax.random.key(cfg.seed + 1))
    model_config = init.config if init is not None else model_config or ModelConfig()
    data = load_dataset(data_folders, folder_weights)
    if model_config.scene_points and data.scenes is None:
        raise ValueError(f"data: a model with scene_points = {model_config.scene_points} needs shards with "
                         f"scene_points (make them again with selgrasp make-grasp-data): {data_folders}")
    rng = np.random.default_rng(cfg.seed)
    order = rng.permutation(len(data.objects))
    held = max(1, int(round(cfg.validation * len(order)))) if len(order) > 1 else 0
    val, fit = data.subset(np.sort(order[:held])), data.subset(np.sort(order[held:]))
    optimizer = _optimizer(cfg)
    model = init if init is not None else GraspNet(model_config, jax.random.key(cfg.seed))
    trained = _trained_arrays(model, cfg)
    state = optimizer.init(eqx.filter(model, trained))
    checkpoints = Path(checkpoints)
    checkpoints.mkdir(parents=True, exist_ok=True)
    step, log = 0, {"train": [], "validation": []}
    latest = checkpoints / "latest.eqx"
    if latest.is_file():
        meta = json.loads((checkpoints / "latest.json").read_text())
        model, state = eqx.tree_deserialise_leaves(latest, (model, state))
        step, log = meta["step"], meta["log"]
        rng = np.random.default_rng([cfg.seed, step])
    control, pads = jnp.asarray(control_points(gripper)), pad_geometry(gripper)

    @eqx.filter_jit
    def update(model, state, batch, key):
        learned, frozen = eqx.partition(model, trained)

        def loss(learned):
            return losses(eqx.combine(learned, frozen), batch, key, control, cfg, pads)

        (_, parts), grads = eqx.filter_value_and_grad(loss, has_aux=True)(learned)
        updates, state = optimizer.update(grads, state, learned)
        return eqx.combine(eqx.apply_updates(learned, updates), frozen), state, parts

    evaluate = eqx.filter_jit(lambda model, batch, key: losses(model, batch, key, control, cfg, pads)[1])

    def save():
        eqx.tree_serialise_leaves(latest, (model, state))
        (checkpoints / "latest.json").write_text(json.dumps(dict(step=step, log=log)))

    start, sums, count = time.perf_counter(), {}, 0
    while step < cfg.steps:
        batch = _batch(fit, _draw(rng, fit, cfg), rng, gripper.max_width, model_config.scene_points)
        model, state, parts = update(model, state, batch, jax.random.key(step))
        step += 1
        for k, v in parts.items():
            sums[k] = sums.get(k, 0.0) + float(v)
        count += 1
        if step % 100 == 0 or step == cfg.steps:
            seconds = round(time.perf_counter() - start, 1)
            log["train"].append(dict(step=step, seconds=seconds, **{k: v / count for k, v in sums.items()}))
            sums, count = {}, 0
            if len(val.objects):
                vrng = np.random.default_rng(12345)
                rows = [evaluate(model, _batch(val, _draw(vrng, val, cfg), vrng, gripper.max_width,
                                               model_config.scene_points), jax.random.key(k)) for k in range(4)]
                log["validation"].append(dict(step=step, **{k: float(np.mean([r[k] for r in rows])) for k in rows[0]}))
            if progress:
                progress(log["train"][-1], log["validation"][-1] if log["validation"] else None)
        if step % cfg.checkpoint_every == 0:
            save()
        if max_seconds is not None and time.perf_counter() - start > max_seconds:
            break
    save()
    return model, log
