"""The learned generator as a ``GraspGenerator``: sample K grasps from the VAE, score them with the evaluator
and optionally refine them against the scene, in one jit-compiled function.

    generator = GraspNetGenerator(gripper)                       # the bundled weights
    grasps = generator(key, points, valid, support_normal=up)    # Grasps, T_camera_grasp
    grasps = generator(key, points, valid, support_normal=up, scene_points=S, scene_valid=V)   # refined
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ...config import GraspNetConfig
from ...kernels import _collision_jax
from ...kernels.collision import gripper_grids
from ...kernels.plane import plane_clearance
from ...robot.gripper import GripperModel
from ...types import Grasps
from .frames import PadGeometry, between_pads, canonical_frame, pad_geometry
from .model import SCALE, SCENE_RADIUS, GraspNet
from .weights import load_weights

AROUND_POINTS = 4096  # scene points near the object the encoder's draw is made from (fixed: one compilation)


def _rotation(w):
    """Rodrigues: the rotation matrix of the rotation vector ``w (3,)`` (smooth at 0)."""
    angle2 = jnp.sum(w * w)
    angle = jnp.sqrt(angle2 + 1e-12)
    K = jnp.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    a = jnp.where(angle2 > 1e-8, jnp.sin(angle) / angle, 1.0 - angle2 / 6)
    b = jnp.where(angle2 > 1e-8, (1 - jnp.cos(angle)) / (angle2 + 1e-12), 0.5 - angle2 / 24)
    return jnp.eye(3) + a * K + b * K @ K


def _cap(step, limit):
    norm = jnp.linalg.norm(step, axis=-1, keepdims=True)
    return step * jnp.minimum(1.0, limit / jnp.maximum(norm, 1e-12))


def _rigid_inverse(T):
    R, t = T[:3, :3], T[:3, 3]
    return jnp.eye(4).at[:3, :3].set(R.T).at[:3, 3].set(-R.T @ t)


def _seat(R, t, w, cloud, pads: PadGeometry, depth, clearance: float):
    """Grasps ``(R (K, 3, 3), t (K, 3), w (K,))`` (canonical) seated on ``cloud (P, 3)`` (canonical units):
    moved along the approach so the pads' centre lies ``depth`` (canonical units; a number or (K,)) past the
    cloud's nearest point between the fingers (``frames.between_pads``), then opened to the points' extent
    across x within the pads' reach plus ``clearance`` m on each side. A grasp with no point between its
    fingers is kept as it is."""
    local, band, nearest, centre = between_pads(R, t, w, cloud, pads, SCALE)
    found = jnp.isfinite(nearest)
    shift = jnp.where(found, nearest + depth - centre, 0.0)
    z = local[..., 2] - shift[:, None]
    held = band & (jnp.abs(z - centre[:, None]) < pads.half_length / SCALE)
    extent = jnp.max(jnp.where(held, jnp.abs(local[..., 0]), 0.0), axis=1) * 2 * SCALE
    w = jnp.where(found, jnp.clip((extent + 2 * clearance) / pads.max_width, 0.0, 1.0), w)
    return t + shift[:, None] * R[:, :, 2], w


def _to_camera(T_camera_canon, R, t, w, max_width):
    pose = jnp.zeros((R.shape[0], 4, 4)).at[:, :3, :3].set(R).at[:, :3, 3].set(t * SCALE).at[:, 3, 3].set(1.0)
    return T_camera_canon @ pose, w * max_width


@functools.partial(jax.jit, static_argnames=("config",))
def sample_grasps(model: GraspNet, key, points, valid, support_normal, max_width, config: GraspNetConfig,
                  sdf=None, scene_points=None, scene_valid=None, support_plane=None, hull=None, around=None,
                  around_valid=None, pads=None):
    """The jit-compiled core: ``Grasps`` (K = ``config.num_candidates``, camera frame) for the cloud
    ``points (N, 3)`` / ``valid (N,)`` (camera frame, m) resting on the support with up-normal
    ``support_normal (3,)``; refined against ``scene_points (M, 3)`` / ``scene_valid (M,)`` when given (and
    ``config.refine_steps`` > 0), and against ``support_plane (4,)`` (n, d: free where n . p + d > 0) when
    given too; ``sdf``: the gripper's ``GripperSDF``, ``hull``: its ``hull_vertices()`` (with the plane);
    ``around (A, 3)`` / ``around_valid (A,)``: the scene near the object the encoder sees (a model with
    ``scene_points``); ``pads``: the gripper's ``PadGeometry``, for ``config.seat_depth`` (see ``_seat``)."""
    k_points, k_latent = jax.random.split(key)
    T_canon_camera = canonical_frame(points, valid, support_normal)
    T_camera_canon = _rigid_inverse(T_canon_camera)
    p = valid.astype(jnp.float32)
    pick = jax.random.choice(k_points, points.shape[0], (model.config.points,), p=p / jnp.maximum(p.sum(), 1.0))
    cloud = (points[pick] @ T_canon_camera[:3, :3].T + T_canon_camera[:3, 3]) / SCALE
    scene = None
    if model.config.scene_points:
        q = around_valid.astype(jnp.float32)
        near = jax.random.choice(jax.random.fold_in(key, 1), around.shape[0], (model.config.scene_points,),
                                 p=q / jnp.sum(q))
        scene = (around[near] @ T_canon_camera[:3, :3].T + T_canon_camera[:3, 3]) / SCALE
    features = model.encode(cloud, scene)
    latent = jax.random.normal(k_latent, (config.num_candidates, model.config.latent))
    R, t, w = jax.vmap(model.decode, in_axes=(None, 0))(features, latent)
    if config.seat_depth is not None:
        depth = jax.vmap(model.seat_depth, in_axes=(None, 0, 0, 0))(features, R, t, w) \
            if config.seat_depth == "learned" else config.seat_depth / SCALE
        t, w = _seat(R, t, w, cloud, pads, depth, config.seat_clearance)
    evaluate = jax.vmap(model.evaluate, in_axes=(None, 0, 0, 0))

    if scene_points is not None and config.refine_steps > 0:
        poses, widths = _to_camera(T_camera_canon, R, t, w, max_width)
        near, near_valid = _collision_jax.nearest_points(sdf, poses, widths, scene_points,
                                                         min(config.near_points, scene_points.shape[0]), scene_valid)

        def objective(turn, shift, opening):
            R1 = jax.vmap(_rotation)(turn) @ R
            t1, w1 = t + shift, jnp.clip(w + opening, 0.0, 1.0)
            success = jax.nn.log_sigmoid(evaluate(features, R1, t1, w1))
            poses, widths = _to_camera(T_camera_canon, R1, t1, w1, max_width)
            cost = _collision_jax.penetration_cost_own_points(sdf, poses, widths, near, config.collision_margin,
                                                              near_valid)
            if support_plane is not None:  # the lowest hull vertex kept a margin above the plane
                clearance = plane_clearance(poses, widths, *hull, sdf, support_plane)
                cost = cost + jnp.maximum(config.collision_margin - clearance, 0.0) ** 2
            return jnp.sum(success - config.collision_weight * cost)

        grad = jax.grad(objective, argnums=(0, 1, 2))

        def step(_, state):
            turn, shift, opening = state
            g_turn, g_shift, g_opening = grad(turn, shift, opening)
            turn = turn + _cap(config.step_size * g_turn, config.max_rotation)
            shift = shift + _cap(config.step_size * g_shift, config.max_translation / SCALE)
            limit = config.max_opening / max_width
            opening = opening + jnp.clip(config.step_size * g_opening, -limit, limit)
            return turn, shift, opening

        zeros = jnp.zeros_like(t)
        turn, shift, opening = jax.lax.fori_loop(0, config.refine_steps, step, (zeros, zeros, jnp.zeros_like(w)))
        R, t, w = jax.vmap(_rotation)(turn) @ R, t + shift, jnp.clip(w + opening, 0.0, 1.0)
    scores = jax.nn.sigmoid(evaluate(features, R, t, w))
    poses, widths = _to_camera(T_camera_canon, R, t, w, max_width)
    u, _, vt = jnp.linalg.svd(poses[:, :3, :3])  # the nearest rotations: float32 products drift up to ~1e-4
    poses = poses.at[:, :3, :3].set(u @ vt)
    enough = jnp.sum(valid) >= 32
    return Grasps(poses, widths, scores, jnp.full(config.num_candidates, enough))


class GraspNetGenerator:
    """``GraspNetGenerator(gripper, config, model)(key, points (N, 3), valid (N,), normals=None,
    support_normal (3,), scene_points=None, scene_valid=None, support_plane=None) -> Grasps``.

    A ``GraspGenerator`` (camera frame, m): K grasps sampled from the VAE, scored by the evaluator (score =
    its probability of success), refined (pose and opening) against the scene cloud when one is given and
    ``config.refine_steps`` > 0, and then also against the support's plane when ``support_plane (4,)`` (n, d:
    free where n . p + d > 0, |n| = 1, camera frame) is given. ``normals`` are ignored; ``support_normal``
    (the up-normal of what the object rests on, camera frame) is required: it fixes the canonical frame.
    ``model``: default the weights of ``config.weights`` or the bundled ones. All grasps are valid when the
    cloud has at least 32 valid points.
    """

    def __init__(self, gripper: GripperModel, config: GraspNetConfig | None = None, model: GraspNet | None = None):
        self.gripper, self.config = gripper, config or GraspNetConfig()
        self.model = model if model is not None else load_weights(self.config.weights)
        if self.config.seat_depth == "learned" and self.model.seat_head is None:
            raise ValueError("graspnet.seat_depth: 'learned' needs weights with a seat-depth head (train-generator "
                             "--seat-head); these have none: give a depth in m or none")
        self._pads = pad_geometry(gripper) if self.config.seat_depth is not None else None  # for _seat

    @property
    def wants_scene(self) -> bool:
        """True when it refines or its model sees the scene (the pipeline then passes the downsampled scene as
        ``scene_points``)."""
        return self.config.refine_steps > 0 or self.model.config.scene_points > 0

    def __call__(self, key, points, valid, normals=None, support_normal=None, scene_points=None,
                 scene_valid=None, support_plane=None) -> Grasps:
        points, valid = jnp.asarray(points, jnp.float32), jnp.asarray(valid, bool)
        if points.ndim != 2 or points.shape[1] != 3 or valid.shape != points.shape[:1]:
            raise ValueError(f"points, valid: expected (N, 3) and (N,), got {points.shape} and {valid.shape}")
        if support_normal is None:
            raise ValueError("support_normal: the learned generator needs the up-normal of the surface the object "
                             "rests on (camera frame; the pipeline passes collision.plane's normal, else the robot "
                             "base's +z: give a collision.plane or a robot pose, --joints or --camera-pose)")
        support_normal = jnp.asarray(support_normal, jnp.float32)
        if support_normal.shape != (3,) or not np.isclose(float(jnp.linalg.norm(support_normal)), 1.0, atol=1e-4):
            raise ValueError(f"support_normal: expected a (3,) unit vector, got {np.asarray(support_normal)}")
        sdf = hull = around = around_valid = None
        if self.model.config.scene_points and scene_points is None:
            raise ValueError(f"scene_points: this model sees the scene around the object "
                             f"(scene_points = {self.model.config.scene_points}): pass the scene cloud")
        if scene_points is not None:
            scene, own, centre = _valid_scene(points, valid, scene_points, scene_valid)
            if self.model.config.scene_points:  # the encoder's: within SCENE_RADIUS (the object's own if none)
                near = scene[np.linalg.norm(scene - centre, axis=1) < SCENE_RADIUS]
                near = near if len(near) else own if len(own) else centre[None]
                around, around_valid = _padded(near[np.linspace(0, len(near) - 1, min(len(near), AROUND_POINTS),
                                                                dtype=int)], AROUND_POINTS)
            count = self.config.refine_points  # the refinement's: the nearest (one compilation for every scene)
            if len(scene) > count:
                scene = scene[np.argpartition(np.linalg.norm(scene - centre, axis=1), count)[:count]]
            scene_points, scene_valid = _padded(scene, count)
            sdf = gripper_grids(self.gripper).sdf
        if support_plane is not None:
            support_plane = np.asarray(support_plane, np.float32)
            if support_plane.shape != (4,) or not np.isclose(np.linalg.norm(support_plane[:3]), 1.0, atol=1e-4):
                raise ValueError(f"support_plane: expected (a, b, c, d) with |(a, b, c)| = 1, got {support_plane}")
            hull = tuple(jnp.asarray(v, jnp.float32) for v in self.gripper.hull_vertices())
            support_plane = jnp.asarray(support_plane) if scene_points is not None else None
        return sample_grasps(self.model, key, points, valid, support_normal, float(self.gripper.max_width),
                             self.config, sdf, scene_points, scene_valid, support_plane, hull, around, around_valid,
                             self._pads)


def _valid_scene(points, valid, scene_points, scene_valid):
    """``(scene (M', 3), own (N', 3), centre (3,))``: the valid rows of ``scene_points (M, 3)`` /
    ``scene_valid (M,)`` (default all) and of the object's ``points`` / ``valid``, and the object's centroid."""
    scene = np.asarray(scene_points, np.float32)
    if scene.ndim != 2 or scene.shape[1] != 3:
        raise ValueError(f"scene_points: expected (M, 3), got {scene.shape}")
    keep = np.ones(len(scene), bool) if scene_valid is None else np.asarray(scene_valid, bool)
    if keep.shape != scene.shape[:1]:
        raise ValueError(f"scene_valid: expected ({len(scene)},), got {keep.shape}")
    own = np.asarray(points, np.float32)[np.asarray(valid, bool)]
    return scene[keep], own, own.mean(axis=0) if len(own) else np.zeros(3, np.float32)


def _padded(rows, size: int):
    """``rows (R <= size, 3)`` padded with zeros to ``(size, 3)``, and ``(size,)`` which rows are real."""
    out = np.zeros((size, 3), np.float32)
    out[:len(rows)] = rows
    return jnp.asarray(out), jnp.asarray(np.arange(size) < len(rows))
