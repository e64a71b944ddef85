"""Weight-free antipodal grasp sampler (stands in for 6-DOF GraspNet until the learned model exists).

For each of G candidates, jit-compiled and deterministic for a key:
1. a first contact p1 drawn uniformly from the valid object points with a normal (given, or PCA normals
   facing the camera);
2. the second contact p2: the object point that makes the best antipodal pair with p1, i.e. that maximises
   the smaller of cos(angle(-n1, a)) and cos(angle(n2, a)), a = (p2 - p1) / |p2 - p1| the closing axis,
   among pairs whose distance fits the gripper (friction-cone test: both angles within atan(mu)). One camera
   sees an object's opposite sides only at its occluding contour, where PCA normals of a one-sided
   neighbourhood tilt towards the camera: give the generator better normals there (the pipeline passes the
   exact contour normals of ``kernels.normals.contour_normals``);
3. an approach direction z perpendicular to a: the viewing ray through the pair's centre projected onto the
   plane normal to a, turned about a by a uniform angle in [-max_approach_spread, +max_approach_spread]
   (so approaches come from the camera's side, where the gripper is);
4. a depth: the pads' centre goes to the pair's centre moved by U(*depth_range) along z (mostly shallower:
   in clutter the fingertips are what hits the support); the pads' centre is where the pads are at the
   grasp's opening, which for the 2F-140 is deeper than ``tcp_depth`` (the open pads).

Score = 1 - (theta_max / cone)^2 in [0, 1], theta_max the larger contact angle, cone = atan(mu): 1 for a
perfect antipodal pair, 0 on the cone's edge (with mu = 0.5, score > 0.8 means both angles < 11.9 deg).
Grasp frame: x = a, z = approach, y = z x x; origin at the gripper base.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..config import AntipodalConfig
from ..kernels.normals import estimate_normals
from ..robot.gripper import GripperModel
from ..types import Grasps

BLOCK = 256  # candidates per step of the pair search: a (BLOCK, N) tile at a time


@functools.partial(jax.jit, static_argnames=("config",))
def _sample(key, points, valid, normals, config: AntipodalConfig, max_width, pad_depths):
    if normals is None:
        normals = estimate_normals(points, valid, config.normal_neighbours)
    cos_cone = float(np.cos(np.arctan(config.friction)))
    k_first, k_angle, k_depth = jax.random.split(key, 3)
    usable = valid & jnp.any(normals != 0.0, axis=-1)
    first = jax.random.categorical(k_first, jnp.where(usable, 0.0, -jnp.inf), shape=(config.num_candidates,))
    max_distance = max_width - config.width_clearance

    def best_partner(i):
        p1, n1 = points[i], normals[i]  # (B, 3)
        d = points[None, :, :] - p1[:, None, :]  # (B, N, 3)
        dist = jnp.linalg.norm(d, axis=-1)
        a = d / jnp.maximum(dist, 1e-9)[..., None]
        cos1 = -jnp.sum(a * n1[:, None, :], axis=-1)
        cos2 = jnp.sum(a * normals[None, :, :], axis=-1)
        quality = jnp.minimum(cos1, cos2)
        fits = usable[None, :] & (dist >= config.min_width) & (dist <= max_distance)
        quality = jnp.where(fits, quality, -jnp.inf)
        j = jnp.argmax(quality, axis=-1)
        return j, jnp.take_along_axis(quality, j[:, None], axis=-1)[:, 0]

    pad = (-config.num_candidates) % BLOCK
    blocks = jnp.pad(first, (0, pad)).reshape(-1, BLOCK)
    second, quality = jax.lax.map(best_partner, blocks)
    second, quality = second.reshape(-1)[: config.num_candidates], quality.reshape(-1)[: config.num_candidates]
    p1, p2 = points[first], points[second]
    axis = p2 - p1
    distance = jnp.linalg.norm(axis, axis=-1)
    x = axis / jnp.maximum(distance, 1e-9)[:, None]
    centre = 0.5 * (p1 + p2)
    view = centre / jnp.maximum(jnp.linalg.norm(centre, axis=-1, keepdims=True), 1e-9)  # camera at the origin
    z0 = view - jnp.sum(view * x, axis=-1, keepdims=True) * x
    z0 = z0 / jnp.maximum(jnp.linalg.norm(z0, axis=-1, keepdims=True), 1e-9)
    y0 = jnp.cross(z0, x)
    angle = jax.random.uniform(k_angle, (config.num_candidates, 1), minval=-1.0, maxval=1.0)
    angle = angle * config.max_approach_spread
    z = jnp.cos(angle) * z0 + jnp.sin(angle) * y0  # rotation about x keeps z perpendicular to x
    y = jnp.cross(z, x)
    low, high = config.depth_range
    depth = jax.random.uniform(k_depth, (config.num_candidates, 1), minval=low, maxval=high)
    widths = jnp.minimum(distance + config.width_clearance, max_width)
    pad_depth = jnp.interp(widths, jnp.linspace(0.0, max_width, pad_depths.shape[0]), pad_depths)[:, None]
    origin = centre + (depth - pad_depth) * z
    poses = jnp.zeros((config.num_candidates, 4, 4), points.dtype)
    poses = poses.at[:, :3, 0].set(x).at[:, :3, 1].set(y).at[:, :3, 2].set(z).at[:, :3, 3].set(origin)
    poses = poses.at[:, 3, 3].set(1.0)
    ok = jnp.isfinite(quality) & (quality >= cos_cone) & usable[first]
    theta = jnp.arccos(jnp.clip(quality, -1.0, 1.0))
    score = jnp.where(ok, jnp.clip(1.0 - (theta / np.arctan(config.friction)) ** 2, 0.0, 1.0), 0.0)
    return Grasps(poses, widths, score, ok)


class AntipodalGenerator:
    """``AntipodalGenerator(gripper, config)(key, points (N, 3), valid (N,), normals=None) -> Grasps``.

    A ``GraspGenerator`` (camera frame): the same key and cloud give the same grasps. ``normals (N, 3)``:
    unit outward normals, (0, 0, 0) where unknown; default: PCA normals facing the camera.
    """

    def __init__(self, gripper: GripperModel, config: AntipodalConfig | None = None):
        self.gripper = gripper
        self.config = config or AntipodalConfig()
        # base -> pads' centre along +z at each opening (the 2F-140's pads go 2.9 cm deeper as they close)
        table = gripper.finger_table()[:, 2] if gripper.finger_parts else np.full(2, gripper.tcp_depth)
        self._pad_depths = jnp.asarray(table, jnp.float32)

    def __call__(self, key, points, valid, normals=None) -> Grasps:
        points = jnp.asarray(points, jnp.float32)
        valid = jnp.asarray(valid, bool)
        if points.ndim != 2 or points.shape[1] != 3 or valid.shape != points.shape[:1]:
            raise ValueError(f"points, valid: expected (N, 3) and (N,), got {points.shape} and {valid.shape}")
        if normals is not None:
            normals = jnp.asarray(normals, jnp.float32)
            if normals.shape != points.shape:
                raise ValueError(f"normals: expected shape {points.shape}, got {normals.shape}")
        return _sample(key, points, valid, normals, self.config, self.gripper.max_width, self._pad_depths)
