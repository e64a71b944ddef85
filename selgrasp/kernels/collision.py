"""Public collision checks: validate once, then dispatch by table.

    backend  | check_collisions                       | penetration_cost
    ---------+----------------------------------------+------------------------------------------
    "jax"    | _collision_jax.collision_mask (the     | _collision_jax.penetration_cost (default;
             | pairs in the grids' boxes, bounded by  | the same culling; its own reverse-mode
             | coarse grids, exact look-ups for the   | rule: grad in poses, widths, points)
             | undecided; early exit; jit-able); on a |
             | GPU with Warp: the Warp tiles in JAX   |
    "warp"   | CUDA: _collision_warp_tiles (two       | _collision_warp penetration (values only)
             | passes over Morton tiles); CPU:        |
             | _collision_warp collide (bucket-culled |
             | covering spheres); both early exit     |
    "numpy"  | _collision_numpy (float64 oracle)      | _collision_numpy (values only)

``jax_warp_kernels`` gives the Warp kernels as functions of JAX arrays for use inside ``jax.jit``
(the mask the tiles' two passes, their tiles built in JAX; the cost a dense scan);
``warp_gripper`` gives it to callers whose data is already in Warp arrays.
"""

from __future__ import annotations

import functools
import threading

import jax
import jax.numpy as jnp
import numpy as np

from ..backend import resolve_backend, warp_device, warp_installed
from ..shapes import pad_rows, padded_size
from ..transforms import as_float_array, check_grasp_poses
from ..types import WIDTH_ROUNDING, GripperSDF
from . import _collision_jax, _collision_numpy, _collision_sharded
from .point_cloud import PointCloud, as_point_cloud


def gripper_sdf(gripper) -> GripperSDF:
    """The ``GripperSDF`` the kernels take: ``gripper`` itself, or ``gripper.sdf()`` for a model that makes one
    (a ``GripperModel``, ``selgrasp.load_gripper()``)."""
    if isinstance(gripper, GripperSDF):
        return gripper
    sdf = getattr(gripper, "sdf", None)
    sdf = sdf() if callable(sdf) else None
    if not isinstance(sdf, GripperSDF):
        raise TypeError("gripper: expected a GripperModel (selgrasp.load_gripper()) or its GripperSDF, got "
                        f"{type(gripper).__name__}")
    return sdf


def _check_inputs(poses, points, sdf: GripperSDF, widths, margin):
    """Validate the public arguments; return float64 ``poses (G,4,4)``, ``widths (G,)``, the points as a
    ``PointCloud`` (validated when made) and the margin."""
    poses, points = check_grasp_poses(poses), as_point_cloud(points)
    max_width, band = float(sdf.max_width), float(sdf.band)
    if widths is None:
        widths = np.full(len(poses), max_width)
    widths = as_float_array(widths, "widths", (len(poses),), allow_empty=True)
    widest = max_width + WIDTH_ROUNDING  # the model's max_width, rounded to float32 in the grids, is the widest
    if len(widths) and (widths.min() < 0 or widths.max() > widest):
        bad = widths[(widths < 0) | (widths > widest)][0]
        raise ValueError(f"widths: expected values in [0, max_width = {max_width:.6g}] m, got {bad}")
    margin = float(margin)
    if not 0.0 <= margin <= band + WIDTH_ROUNDING:
        raise ValueError(f"margin: expected 0 <= margin <= gripper.band = {band:.6g} m, got {margin}")
    return poses, widths, points, margin


def _cached_by_identity(make):
    """``make(sdf, *rest)`` cached on the identity of ``sdf`` (a ``GripperSDF`` holds arrays: no hash) and the
    hashable ``rest``; eight entries, each holding its ``sdf`` so that its id stays its own; one thread at a
    time makes an entry."""
    cache: dict = {}
    lock = threading.Lock()

    @functools.wraps(make)
    def cached(gripper, *rest):
        sdf = gripper_sdf(gripper)
        key = (id(sdf), *rest)
        with lock:
            if key not in cache:
                if len(cache) >= 8:
                    cache.pop(next(iter(cache)))
                cache[key] = (sdf, make(sdf, *rest))
            return cache[key][1]

    cached.cache_clear = cache.clear
    return cached


@_cached_by_identity
def _kernel_grids(sdf: GripperSDF) -> _collision_jax.KernelGrids:
    """The gripper's grids and their coarse bounds as concrete JAX arrays, cached: made eagerly even when the
    first call comes from inside a caller's ``jax.jit`` (a cached tracer would break every later call)."""
    with jax.ensure_compile_time_eval():
        return _collision_jax.prepare(sdf)


def gripper_grids(gripper) -> _collision_jax.KernelGrids:
    """The gripper's grids as the JAX kernels take them (``.sdf``: its ``GripperSDF`` as concrete JAX arrays),
    for ``collision_mask`` in a caller's own jitted code (pass them in as an argument or close over them;
    made once per gripper). ``gripper``: a ``GripperModel`` or its ``GripperSDF``."""
    return _kernel_grids(gripper)


def collision_mask(grids, poses, widths, points, valid=None, margin: float = 0.0):
    """Pure and jit-able: ``(G,)`` bool, True where a valid point lies inside the gripper or closer than
    ``margin`` (m, at most the grids' band).

    grids: ``gripper_grids(gripper)``; poses: ``(G, 4, 4)`` T_world_grasp; widths: ``(G,)`` openings, m;
    points: ``(N, 3)`` world frame, m; valid: ``(N,)`` bool or None (all). No checks and no padding (what
    ``check_collisions`` adds): a new G or N compiles anew; call it with fixed, padded shapes. On a GPU with
    warp-lang installed it runs the Warp tiles' kernels through Warp's JAX interop (``_warp_in_jax``), else
    the pure-JAX kernel."""
    if _warp_in_jax():
        return _tiled_mask(grids, poses, widths, points, jnp.ones(points.shape[0], bool) if valid is None else valid,
                           margin)
    return _collision_jax.collision_mask(grids, poses, widths, points, margin, None, valid)


@functools.cache
def _warp_in_jax() -> bool:
    """Whether the JAX backend's check runs on Warp's tiles (``_collision_warp_tiles.jax_collision_mask``):
    when JAX's default device is a GPU that Warp sees too (there 8x faster than the pure-JAX kernel,
    benchmarks/pages/collision.md). The pure-JAX kernels stay for the CPU and for every gradient."""
    return jax.default_backend() == "gpu" and warp_installed() and warp_device().startswith("cuda")


@jax.jit
def _tiled_mask(grids, poses, widths, points, valid, margin):
    from . import _collision_warp_tiles as tiles

    return tiles.jax_collision_mask(tiles.grip_arrays(jnp, grids.sdf, grids.lipschitz), poses, widths, points,
                                    valid, margin)


@_cached_by_identity
def _warp_gripper(sdf: GripperSDF, device: str):
    from ._collision_warp_gripper import WarpGripper

    return WarpGripper(sdf, device)


GRASPS_PER_CALL = 1024  # the JAX backend checks grasps in calls of this many, fewer padded (_padded_grasps)


def _padded_grasps(n_grasps: int, n_points: int) -> int:
    """The JAX kernel's grasp count for ``n_grasps`` (<= ``GRASPS_PER_CALL``) against ``n_points`` (padded)
    points: a power of two, at least the largest one a block holds (up to ``GRASPS_PER_CALL``), since a
    block's time hardly depends on its count and each new count compiles a kernel (a planner's few survivors
    would compile one each)."""
    per_block = _collision_jax.grasps_per_block(n_points)
    return padded_size(max(n_grasps, min(GRASPS_PER_CALL, 1 << (per_block.bit_length() - 1))))


def check_collisions(poses, points, gripper, widths=None, margin: float = 0.0,
                     backend: str = "auto", devices=None) -> np.ndarray:
    """Which grasps collide with a point cloud.

    poses:   ``(G, 4, 4)`` ``T_world_grasp`` (grasp frame: origin at the gripper base, +z approach,
             +x closing), rigid, metres
    points:  ``(N, 3)`` scene points in the world frame, metres (N = 0: nothing collides), or a
             ``PointCloud`` of them (made once for many checks: validated once, its device copies kept)
    gripper: a ``GripperModel`` (``selgrasp.load_gripper()``) or its ``GripperSDF`` (``gripper.sdf()``)
    widths:  ``(G,)`` openings in [0, gripper.max_width] m; default: fully open
    margin:  clearance in [0, gripper.band] m; a point closer than this to the gripper counts as a hit
    backend: ``"auto" | "jax" | "warp" | "numpy"`` (see ``selgrasp.backend``)
    devices: None (one device: JAX's default, or Warp's first CUDA device, else the CPU), or the grasps split
             evenly over several: "all" (every device JAX sees; with Warp, every CUDA device), a count, or
             a list of JAX devices (``_collision_sharded``; the verdicts are the one-device ones). Not for
             ``"numpy"``.

    Returns ``(G,)`` bool, True = some point is inside the gripper (or within ``margin`` of it).
    """
    sdf = gripper_sdf(gripper)
    poses, widths, cloud, margin = _check_inputs(poses, points, sdf, widths, margin)
    backend = resolve_backend(backend)
    if devices is not None and backend == "numpy":
        raise ValueError("devices: the numpy backend runs on the host alone; use backend 'jax' or 'warp'")
    if len(poses) == 0 or len(cloud) == 0:
        return np.zeros(len(poses), dtype=bool)
    if backend == "numpy":
        return _collision_numpy.collision_mask(sdf, poses, widths, cloud.points, margin)
    if backend == "warp" and devices is None:
        warp = _warp_gripper(sdf, warp_device())
        return warp.collision_mask(poses, widths, cloud.warp_scene(warp, warp.mask_scene), margin)
    if backend == "warp" or (devices is not None and _warp_in_jax()):  # several devices: a launch per GPU
        names = _collision_sharded.warp_devices(devices)
        return _collision_sharded.warp_mask([_warp_gripper(sdf, name) for name in names], cloud, poses, widths,
                                            margin)
    # padded (masked out) to a bucket of sizes, the grasps in calls of at most GRASPS_PER_CALL: a planner's
    # varying grasps and clouds compile one kernel per point bucket (and a few for the fewest grasps)
    G, grids = len(poses), _kernel_grids(sdf)
    poses, widths = poses.astype(np.float32), widths.astype(np.float32)
    if devices is not None:
        devices = _collision_sharded.jax_devices(devices)
        on_each = _collision_sharded.replicated(devices)
        grids = _replicated_grids(sdf, on_each)
        if len(cloud) > _collision_sharded.POINTS_PER_DEVICE and len(devices) > 1:  # too large to copy to each
            points, point_valid = cloud.jax_arrays(_collision_sharded.points_split(devices), len(devices))
            per_call = _padded_grasps(min(G, GRASPS_PER_CALL), len(point_valid) // len(devices))
            return _collision_sharded.jax_mask(grids, poses, widths, points, point_valid, margin, devices, per_call,
                                               split_points=True)
        points, point_valid = cloud.jax_arrays(on_each)
        per_call = _padded_grasps(min(-(-G // len(devices)), GRASPS_PER_CALL), len(point_valid))
        return _collision_sharded.jax_mask(grids, poses, widths, points, point_valid, margin, devices, per_call)
    points, point_valid = cloud.jax_arrays()
    if _warp_in_jax():  # every grasp in one call: the tiles are built once
        G_pad = padded_size(G, per_octave=2)
        return np.asarray(_tiled_mask(grids, pad_rows(poses, G_pad, np.eye(4)), pad_rows(widths, G_pad, 0.0),
                                      points, point_valid, np.float32(margin)))[:G]
    per_call, hits = _padded_grasps(min(G, GRASPS_PER_CALL), len(point_valid)), []
    for start in range(0, G, per_call):  # dispatched one after the other, read back together
        rows = slice(start, start + per_call)
        hits.append(_collision_jax.collision_mask(
            grids, pad_rows(poses[rows], per_call, np.eye(4)), pad_rows(widths[rows], per_call, 0.0),
            points, margin, np.arange(per_call) < min(per_call, G - start), point_valid))
    return np.concatenate([np.asarray(hit) for hit in hits])[:G]


@_cached_by_identity
def _replicated_grids(sdf: GripperSDF, sharding) -> _collision_jax.KernelGrids:
    """The kernel grids on every device of ``sharding`` (one copy per device, made once per device set)."""
    return jax.device_put(_kernel_grids(sdf), sharding)


def penetration_cost(poses, points, gripper, widths=None, margin: float = 0.0,
                     backend: str = "jax"):
    """Smooth collision cost per grasp: ``(G,)`` sum over points of ``max(margin - signed distance, 0)^2``
    in m^2, zero when every point is at least ``margin`` outside the gripper, growing with depth.

    Arguments as ``check_collisions``; widths default to fully open. With ``backend="jax"`` (the default)
    it takes and returns JAX arrays and is differentiable with ``jax.grad`` (reverse mode, first order:
    not ``jax.jvp``/``jacfwd``) in poses, widths and points, only the pairs near a gripper contributing;
    shapes are always checked, values (finiteness, rigidity, width range) only when the arguments are
    concrete, not when traced inside ``jax.jit``. ``"warp"`` and ``"numpy"`` return NumPy values (no
    gradient), for checking and for speed.
    """
    backend, sdf = resolve_backend(backend), gripper_sdf(gripper)
    if backend != "jax":
        poses, widths, cloud, margin = _check_inputs(poses, points, sdf, widths, margin)
        if len(poses) == 0 or len(cloud) == 0:
            return np.zeros(len(poses))
        if backend == "numpy":
            return _collision_numpy.penetration_cost(sdf, poses, widths, cloud.points, margin)
        warp = _warp_gripper(sdf, warp_device())
        return warp.penetration_cost(poses, widths, cloud.warp_scene(warp, "buckets"), margin)
    if isinstance(points, PointCloud):
        points = points.points
    if widths is None:
        widths = jnp.full(jnp.shape(poses)[:1], sdf.max_width, jnp.float32)
    if not any(isinstance(a, jax.core.Tracer) for a in (poses, points, widths, margin)):
        _check_inputs(np.asarray(poses), np.asarray(points), sdf, np.asarray(widths), margin)
    elif (jnp.ndim(poses) != 3 or jnp.shape(poses)[1:] != (4, 4) or jnp.ndim(points) != 2
          or jnp.shape(points)[1] != 3 or jnp.shape(widths) != jnp.shape(poses)[:1]):
        raise ValueError(f"poses, points, widths: expected (G, 4, 4), (N, 3) and (G,), got {jnp.shape(poses)}, "
                         f"{jnp.shape(points)} and {jnp.shape(widths)}")
    return _collision_jax.penetration_cost(_kernel_grids(sdf), jnp.asarray(poses, jnp.float32),
                                           jnp.asarray(widths, jnp.float32), jnp.asarray(points, jnp.float32),
                                           margin)


def warp_gripper(gripper, device: str | None = None):
    """The gripper resident on a Warp device (default: CUDA when present, else the CPU), for callers
    whose data already lives in Warp arrays::

        wg = selgrasp.warp_gripper(gripper)
        buckets = wg.buckets(points_wp, (lo, hi))       # (N,) wp.vec3, world frame; bounds of the points
        hit = wg.collide(poses_wp, widths_wp, buckets)  # (G,) wp.mat44 T_world_grasp, (G,) float -> (G,) int32
        cost = wg.penetration(poses_wp, widths_wp, buckets, margin=0.01)

    Inputs are not validated on this path (``check_collisions`` does that for NumPy input).
    """
    return _warp_gripper(gripper, device or warp_device())


def jax_warp_kernels(gripper, margin: float = 0.0):
    """The Warp collision check and penetration cost as JAX functions, for use inside ``jax.jit`` (CPU or
    CUDA, through Warp's JAX interop).

    Returns ``(mask, cost)``, each ``f(poses (G,4,4), widths (G,), points (N,3), point_valid (N,) bool)`` on
    float32 JAX arrays, frames and units as ``check_collisions``: ``mask -> (G,) bool`` (True = collides),
    ``cost -> (G,) float32`` (``penetration_cost`` values, m^2; not differentiable: use
    ``penetration_cost`` for gradients). The gripper and ``margin`` are fixed when they are made. The mask
    is the Warp tiles' two passes (``collision_mask``'s on a GPU); the cost scans every valid point per
    grasp, so for large clouds prefer ``penetration_cost``.
    """
    sdf = gripper_sdf(gripper)
    margin = _check_inputs(np.zeros((0, 4, 4)), np.zeros((0, 3)), sdf, None, margin)[3]
    warp_device()  # initialise Warp quietly
    from ._collision_warp import jax_penetration

    grids, margin32 = _kernel_grids(sdf), np.float32(margin)

    def mask(poses, widths, points, point_valid):
        return _tiled_mask(grids, poses, widths, points, point_valid, margin32)

    return mask, jax_penetration(sdf, margin)
