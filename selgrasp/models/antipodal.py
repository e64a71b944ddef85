"""Weight-free antipodal grasp sampler (stage 9's default wherever the learned generator is not shown to be
better).

Dex-Net's antipodal sampler on a single-view cloud, with the flat pads of a parallel-jaw gripper. For each of G
candidates, jit-compiled and deterministic for a key:
1. a first contact p1 drawn from the valid object points with a normal (given, or PCA normals facing the
   camera), mostly among those whose normal is within 30 degrees of perpendicular to the viewing ray: one
   camera sees both sides of a pair only at the object's occluding contour (the pipeline passes the exact
   contour normals of ``kernels.normals.contour_normals``); points that face the camera are drawn 1000x less;
2. the closing axis x = -n1, or, given the normal of the surface the object rests on, -n1 turned towards
   level until it is at most ``max_axis_tilt`` from it (a parallel gripper lifting from a bed closes nearly
   level: its 0.2 m wide palm leaves little room for a tilt);
3. an approach z perpendicular to x: the viewing ray through p1 projected onto the plane normal to x, turned
   about x by a uniform angle in [-max_approach_spread, +max_approach_spread] (so approaches come from the
   camera's side, where the gripper is), and, given the support's normal, turned about x to descend at least
   ``min_approach_descent`` below level (a hand approaching level or from below puts its palm into the support);
   and a depth: the pads' centres go U(*depth_range) past p1 along z
   (mostly shallower: in clutter the fingertips are what hits the support);
3b. given the support's normal, ``above_share`` of the candidates come from above instead: p1 any object
   point, x level in a uniform direction, z down the normal tilted about x by up to ``max_above_tilt``, and
   the pads' centres at a uniform height between the lowest that keeps the fingertips
   ``fingertip_clearance`` over the object's lowest point and the object's top (deep between the pads, not by
   the top few millimetres: lying markers, bricks, boxes and bowl rims are grasped so);
4. the contacts: the flat pads, closing along x on the line through p1 at that depth, first touch the
   object points under them (within the pad's half width across and half length along the approach)
   outermost along -x and +x; their distance must fit the gripper; each contact's normal is the mean normal of
   its patch (the points under the pad within ``PATCH`` of it along x: a D435's noise tilts single normals by
   tens of degrees); both pass the friction-cone test: cos(angle(-n_near, x)) and cos(angle(n_far, x)) at
   least cos(atan(mu)). A face whose normal would point away from the camera (a box's back, the far side of
   most pairs a single view gives) is not seen: the seen contact's angle stands for both (the object is taken
   to mirror itself). The pads' centre goes midway. It is where the pads are at the grasp's opening, which for
   the 2F-140 is deeper than ``tcp_depth``.

Score = 1 - (theta_max / cone)^2 in [0, 1], theta_max the larger contact angle, cone = atan(mu): 1 for a
perfect antipodal pair, 0 on the cone's edge (with mu = 0.8, score > 0.8 means both angles < 17.3 deg). Priority
(the order among the grasps that pass every stage) = score (1 - centring lever^2); lever: the object's centroid's
distance from the closing line, level and across it when the support is known (the arm its weight turns the
object about the pads with), over the object's radius. A grasp off the centroid (a bowl's rim) is tried after
the centred ones, not ruled out.
Grasp frame: x = closing axis, z = approach, y = z x x; origin at the gripper base.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..config import AntipodalConfig
from ..kernels.normals import estimate_normals
from ..robot.gripper import FINGER_TABLE_SIZE, GripperModel
from ..types import Grasps

BLOCK = 256  # candidates per step of the pair search: a (BLOCK, N) tile at a time
PATCH = 0.003  # m: a contact's patch, the points under the pad this close to the contact along the closing axis
HIDDEN = 0.1  # a contact face whose normal makes cos > this with the viewing ray faces away: not seen


@functools.partial(jax.jit, static_argnames=("config", "pad_half"))
def _sample(key, points, valid, normals, support_normal, config: AntipodalConfig, max_width, pad_depths, pad_half):
    if normals is None:
        normals = estimate_normals(points, valid, config.normal_neighbours)
    cos_cone = float(np.cos(np.arctan(config.friction)))
    g = config.num_candidates
    k_side, k_above, k_depth = jax.random.split(key, 3)
    usable = valid & jnp.any(normals != 0.0, axis=-1)
    rays = points / jnp.maximum(jnp.linalg.norm(points, axis=-1, keepdims=True), 1e-9)
    above = 0 if support_normal is None else int(round(config.above_share * g))  # step 3b's candidates
    p1, x, z = _side_on(k_side, points, usable, normals, rays, support_normal, config, g - above)
    low, high = config.depth_range
    depth = jax.random.uniform(k_depth, (g - above,), minval=low, maxval=high)
    if above:
        p1_a, x_a, z_a, depth_a = _from_above(k_above, points, usable, support_normal, config, above, pad_half)
        p1, x, z = (jnp.concatenate(pair) for pair in ((p1, p1_a), (x, x_a), (z, z_a)))
        depth = jnp.concatenate([depth, depth_a])
    y = _unit(jnp.cross(z, x))
    z = jnp.cross(x, y)  # exactly orthonormal in float32

    def contacts(block):
        """Where the two pads, closing along x with their centres on the line through p1 (moved ``depth``
        along z), first touch the object: the object points under the pads outermost along -x and +x, and the
        mean normal of each contact's patch (the points under the pad within ``PATCH`` of it along x)."""
        q1, bx, by, bz, bdepth = block

        def offset(axis):  # (B, N): (points - q1) . axis, as a matrix product
            return axis @ points.T - jnp.sum(q1 * axis, axis=-1, keepdims=True)

        along = offset(bx)
        under = (usable[None, :] & (jnp.abs(offset(by)) <= pad_half[0])
                 & (jnp.abs(offset(bz) - bdepth[:, None]) <= pad_half[1]))
        t_near = jnp.min(jnp.where(under, along, jnp.inf), axis=-1)
        t_far = jnp.max(jnp.where(under, along, -jnp.inf), axis=-1)
        patch_near = (under & (along <= t_near[:, None] + PATCH)).astype(points.dtype)
        patch_far = (under & (along >= t_far[:, None] - PATCH)).astype(points.dtype)
        return (t_near, t_far, _unit(patch_near @ normals), _unit(patch_far @ normals), _unit(patch_near @ points),
                _unit(patch_far @ points))

    pad = (-g) % BLOCK
    blocks = tuple(jnp.pad(v, ((0, pad),) + ((0, 0),) * (v.ndim - 1)).reshape(-1, BLOCK, *v.shape[1:])
                   for v in (p1, x, y, z, depth))
    t_near, t_far, n_near, n_far, ray_near, ray_far = (v.reshape(-1, *v.shape[2:])[:g]
                                                       for v in jax.lax.map(contacts, blocks))
    distance = t_far - t_near
    cos_near, cos_far = jnp.sum(-n_near * x, axis=-1), jnp.sum(n_far * x, axis=-1)
    # A pad's face of the object is seen only if it faces the camera; the one that faces away is hidden (a
    # single view sees one side of most pairs): it is taken to mirror the seen one.
    seen_near, seen_far = jnp.sum(-x * ray_near, axis=-1) < HIDDEN, jnp.sum(x * ray_far, axis=-1) < HIDDEN
    quality = jnp.where(seen_near & seen_far, jnp.minimum(cos_near, cos_far), jnp.where(seen_near, cos_near, cos_far))
    fits = (distance >= config.min_width) & (distance <= max_width - config.width_clearance)
    quality = jnp.where(fits, quality, -jnp.inf)  # no pair under the pads: distance -inf, never fits
    centre = p1 + (0.5 * (t_near + t_far))[:, None] * x
    widths = jnp.minimum(jnp.where(fits, distance, 0.0) + config.width_clearance, max_width)
    pad_depth = jnp.interp(widths, jnp.linspace(0.0, max_width, pad_depths.shape[0]), pad_depths)
    origin = centre + (depth - pad_depth)[:, None] * z
    poses = jnp.zeros((g, 4, 4), points.dtype)
    poses = poses.at[:, :3, 0].set(x).at[:, :3, 1].set(y).at[:, :3, 2].set(z).at[:, :3, 3].set(origin)
    poses = poses.at[:, 3, 3].set(1.0)
    ok = (quality >= cos_cone) & (seen_near | seen_far)
    theta = jnp.arccos(jnp.clip(quality, -1.0, 1.0))
    score = jnp.where(ok, jnp.clip(1.0 - (theta / np.arctan(config.friction)) ** 2, 0.0, 1.0), 0.0)
    lever = _lever(points, usable, centre + depth[:, None] * z, x, support_normal)
    paired = distance >= config.min_width  # codes of types.GENERATOR_REJECTIONS
    rejected = jnp.where(ok, 0, jnp.where(~paired, 1, jnp.where(~fits, 2, 3))).astype(jnp.int8)
    return Grasps(poses, widths, score, ok, rejected, score * (1.0 - config.centring * lever**2))


def _lever(points, usable, pad_centres, x, up):
    """``(G,)`` in [0, 1]: how far the object's centroid lies from each grasp's closing line (through the pads'
    centre along x), over the object's radius: across x and level when the support's normal ``up`` is known
    (the lever arm of its weight about the grasp), else all the way across x."""
    weight = usable.astype(points.dtype)
    mid = (weight @ points) / jnp.maximum(weight.sum(), 1.0)
    radius = jnp.maximum(jnp.max(jnp.where(usable, jnp.linalg.norm(points - mid, axis=-1), 0.0)), 1e-6)
    d = mid - pad_centres
    if up is None:
        off = jnp.linalg.norm(d - jnp.sum(d * x, axis=-1, keepdims=True) * x, axis=-1)
    else:
        off = jnp.abs(jnp.sum(d * _unit(jnp.cross(x, up)), axis=-1))
    return jnp.minimum(off / radius, 1.0)


def _side_on(key, points, usable, normals, rays, support_normal, config: AntipodalConfig, g: int):
    """Steps 1-3 of the module docstring for ``g`` candidates: first contacts ``p1 (g, 3)``, closing axes
    ``x`` and approaches ``z`` (unit, perpendicular)."""
    k_first, k_angle = jax.random.split(key)
    side_on = jnp.abs(jnp.sum(rays * normals, axis=-1)) < 0.5  # normal within 30 deg of perpendicular
    logits = jnp.where(usable, jnp.where(side_on, 0.0, -np.log(1000.0)), -jnp.inf)
    first = _draw(k_first, logits, g)
    p1 = points[first]
    x = _unit(-normals[first])
    if support_normal is not None:  # tilt the axis to at most max_axis_tilt from level
        rise = jnp.sum(x * support_normal, axis=-1, keepdims=True)
        level = _unit(x - rise * support_normal)
        limit = float(np.sin(config.max_axis_tilt))
        x = _unit(jnp.where(jnp.abs(rise) <= limit, x, np.sqrt(1 - limit**2) * level
                            + jnp.sign(rise) * limit * support_normal))
    z0 = _unit(rays[first] - jnp.sum(rays[first] * x, axis=-1, keepdims=True) * x)  # camera at the origin
    angle = jax.random.uniform(k_angle, (g, 1), minval=-1.0, maxval=1.0) * config.max_approach_spread
    z = jnp.cos(angle) * z0 + jnp.sin(angle) * jnp.cross(z0, x)  # rotation about x keeps z perpendicular to x
    if support_normal is not None:  # turn approaches that descend less than min_approach_descent down to it
        z = _descend(z, x, support_normal, float(np.sin(config.min_approach_descent)))
    return p1, x, z


def _from_above(key, points, usable, up, config: AntipodalConfig, g: int, pad_half):
    """Step 3b of the module docstring for ``g`` candidates: ``(p1, x, z, depth)``; the closing axes level in
    every direction, the approaches down the support's normal ``up`` tilted about x by at most
    ``max_above_tilt``, and the pads' centres at a height over the object's lowest point that keeps the
    fingertips ``fingertip_clearance`` above it, up to the object's top."""
    k_first, k_turn, k_tilt, k_height = jax.random.split(key, 4)
    first = _draw(k_first, jnp.where(usable, 0.0, -jnp.inf), g)
    p1 = points[first]
    e1 = _unit(jnp.cross(up, jnp.where(jnp.abs(up[0]) < 0.9, jnp.array([1.0, 0.0, 0.0]), jnp.array([0.0, 1.0, 0.0]))))
    e2 = jnp.cross(up, e1)
    turn = jax.random.uniform(k_turn, (g, 1), maxval=np.pi)
    x = jnp.cos(turn) * e1 + jnp.sin(turn) * e2
    tilt = jax.random.uniform(k_tilt, (g, 1), minval=-1.0, maxval=1.0) * config.max_above_tilt
    z = jnp.cos(tilt) * -up + jnp.sin(tilt) * jnp.cross(x, -up)
    height = jnp.where(usable, points @ up, jnp.nan)
    bottom, top = jnp.nanmin(height), jnp.nanmax(height)
    low = bottom + pad_half[1] * jnp.cos(tilt[:, 0]) + config.fingertip_clearance  # the pad's centre, over up
    centre = low + jax.random.uniform(k_height, (g,)) * jnp.maximum(top - low, 0.0)
    depth = (p1 @ up - centre) / jnp.cos(tilt[:, 0])  # along z from p1
    return p1, x, z, depth


def _draw(key, logits, g: int):
    """``(g,)`` indices drawn with probabilities softmax(``logits``) (-inf: never), by the inverse of their
    cumulative sum: O(N + g log N), where ``jax.random.categorical``'s Gumbel noise is O(g N) (150 ms for
    2 000 draws of 2 048 points on a 2-core CPU, against 0.4 ms)."""
    p = jax.nn.softmax(logits)
    cumulative = jnp.cumsum(p)
    u = jax.random.uniform(key, (g,)) * cumulative[-1]
    last = p.shape[0] - 1 - jnp.argmax(p[::-1] > 0)  # rounding can put u at the top: the last drawable one
    return jnp.minimum(jnp.searchsorted(cumulative, u, side="right"), last)


def _descend(z, x, up, sin_min):
    """Approaches ``z (G, 3)`` (perpendicular to the closing axes ``x``) that point less than asin(sin_min)
    below level (``up``: the support's normal) turned about x until they do (as far as x's tilt allows)."""
    down = _unit(jnp.sum(up * x, axis=-1, keepdims=True) * x - up)  # steepest descent perpendicular to x
    across = _unit(z - jnp.sum(z * down, axis=-1, keepdims=True) * down)  # level, perpendicular to x
    reach = jnp.maximum(-jnp.sum(down * up, axis=-1, keepdims=True), 1e-6)  # descent of `down` (cos of x's tilt)
    s = jnp.minimum(sin_min / reach, 1.0)
    turned = jnp.sqrt(1.0 - s**2) * across + s * down
    return jnp.where(-jnp.sum(z * up, axis=-1, keepdims=True) < sin_min, turned, z)


def _unit(v):
    return v / jnp.maximum(jnp.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


class AntipodalGenerator:
    """``AntipodalGenerator(gripper, config)(key, points (N, 3), valid (N,), normals=None,
    support_normal=None) -> Grasps``.

    A ``GraspGenerator`` (camera frame): the same key and cloud give the same grasps. ``normals (N, 3)``:
    unit outward normals, (0, 0, 0) where unknown; default: PCA normals facing the camera.
    ``support_normal (3,)``: unit up-normal of the surface the object rests on; closing axes are then level.
    """

    def __init__(self, gripper: GripperModel, config: AntipodalConfig | None = None):
        self.gripper = gripper
        self.config = config or AntipodalConfig()
        # base -> pads' centre along +z at each opening (the 2F-140's pads go 2.9 cm deeper as they close)
        widths = np.linspace(0.0, gripper.max_width, FINGER_TABLE_SIZE)
        self._pad_depths = jnp.asarray(gripper.pad_depth(widths), jnp.float32)
        # half the pad's extent across (y) and along (z) the approach: the far side of a pair may touch anywhere
        # under it; a gripper without moving fingers is treated as point contacts (1 mm)
        pad = gripper.finger_parts[0].extents[1:] / 2 if gripper.finger_parts else np.full(2, 0.001)
        self._pad_half = tuple(float(v) for v in pad)

    def __call__(self, key, points, valid, normals=None, support_normal=None) -> Grasps:
        points = jnp.asarray(points, jnp.float32)
        valid = jnp.asarray(valid, bool)
        if points.ndim != 2 or points.shape[1] != 3 or valid.shape != points.shape[:1]:
            raise ValueError(f"points, valid: expected (N, 3) and (N,), got {points.shape} and {valid.shape}")
        if normals is not None:
            normals = jnp.asarray(normals, jnp.float32)
            if normals.shape != points.shape:
                raise ValueError(f"normals: expected shape {points.shape}, got {normals.shape}")
        if support_normal is not None:
            support_normal = jnp.asarray(support_normal, jnp.float32)
            if support_normal.shape != (3,) or not np.isclose(float(jnp.linalg.norm(support_normal)), 1.0, atol=1e-4):
                raise ValueError(f"support_normal: expected a (3,) unit vector, got {np.asarray(support_normal)}")
        return _sample(key, points, valid, normals, support_normal, self.config, self.gripper.max_width,
                       self._pad_depths, self._pad_half)
