"""The collision check over several devices (``check_collisions(..., devices=...)``): the grasps split evenly,
every device checking its share against the whole cloud (replicated); past ``POINTS_PER_DEVICE`` points (a cloud
too large to copy to each device) the cloud is split instead, every device checking every grasp against its
share of the points, and a grasp collides where any share says so.

JAX: ``jax.shard_map`` over a one-axis mesh of the devices, each device running the single-device kernel on
``per_call`` grasps of a call of ``len(devices) * per_call``, so a device's compiled shape is the one-device
path's. Warp: one ``WarpGripper`` per CUDA device, each launched from its own thread on its share (Warp
launches release the GIL), the cloud's scene structures built once per device (``PointCloud.warp_scene``).
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ..shapes import pad_rows
from . import _collision_jax


def jax_devices(devices) -> list:
    """``devices`` as a list of JAX devices: "all" (``jax.devices()``), an int n (the first n), or a list of
    devices; a ValueError names what came otherwise."""
    every = jax.devices()
    if isinstance(devices, str) and devices == "all":
        return every
    if isinstance(devices, int) and not isinstance(devices, bool):
        if not 1 <= devices <= len(every):
            raise ValueError(f"devices: expected 1..{len(every)} (the devices JAX sees), got {devices}")
        return every[:devices]
    if isinstance(devices, (list, tuple)) and devices and all(isinstance(d, jax.Device) for d in devices):
        return list(devices)
    raise ValueError(f"devices: expected 'all', a count or a list of jax devices, got {devices!r}")


def warp_devices(devices) -> list[str]:
    """``devices`` as Warp device names: "all" (every CUDA device, else the CPU), a count n (the first n CUDA
    devices), or a list of JAX devices (their CUDA ordinals, or the CPU)."""
    import warp as wp

    cuda = [d.alias for d in wp.get_cuda_devices()]
    if isinstance(devices, str) and devices == "all":
        return cuda or ["cpu"]
    if isinstance(devices, int) and not isinstance(devices, bool):
        if not 1 <= devices <= max(len(cuda), 1):
            raise ValueError(f"devices: expected 1..{max(len(cuda), 1)} (the devices Warp sees), got {devices}")
        return cuda[:devices] or ["cpu"]
    return sorted({f"cuda:{d.id}" if d.platform == "gpu" else "cpu" for d in jax_devices(devices)})


def mesh_of(devices: list) -> Mesh:
    """A one-axis ("devices") mesh of ``devices``."""
    return Mesh(np.array(devices), ("devices",))


def replicated(devices: list) -> NamedSharding:
    """The sharding that puts a whole array on each of ``devices`` (the grids and the cloud)."""
    return NamedSharding(mesh_of(devices), PartitionSpec())


def points_split(devices: list) -> NamedSharding:
    """The sharding that splits an array's first axis over ``devices`` (a large cloud)."""
    return NamedSharding(mesh_of(devices), PartitionSpec("devices"))


POINTS_PER_DEVICE = 1 << 23  # past this many cloud points per device, the points are split instead of the grasps


@functools.lru_cache(maxsize=16)
def _sharded_kernel(devices: tuple, margin: float, split_points: bool):
    """The single-device kernel mapped over ``devices``, jitted once per device set, margin and split: the
    grasps, widths and their validity split and the grids, points and point validity whole on each device;
    or (``split_points``) the points split and every grasp on each device, the hits ``(n, G)``, a row per
    device's share of the points."""
    split, whole = PartitionSpec("devices"), PartitionSpec()
    grasps, points = (whole, split) if split_points else (split, whole)

    def local(grids, poses, widths, grasp_valid, points, point_valid):
        hit = _collision_jax.collision_mask(grids, poses, widths, points, margin, grasp_valid, point_valid)
        return hit[None] if split_points else hit

    return jax.jit(jax.shard_map(local, mesh=mesh_of(list(devices)), in_specs=(whole, *[grasps] * 3, points, points),
                                 out_specs=split, check_vma=False))


def jax_mask(grids, poses, widths, points, point_valid, margin: float, devices: list, per_call: int,
             split_points: bool = False) -> np.ndarray:
    """``(G,)`` bool over ``devices``, float32 ``poses (G, 4, 4)`` and ``widths (G,)``; ``grids``, ``points
    (N_pad, 3)`` and ``point_valid`` as the one-device path pads them, already placed (``replicated``; or, with
    ``split_points``, ``points_split`` and padded to a multiple of ``len(devices)``). The grasps in calls of
    ``len(devices) * per_call`` split over the devices, or of ``per_call`` each on every device with the points
    split (a grasp collides where any share says so); the last call padded, its pad reported free."""
    kernel, G = _sharded_kernel(tuple(devices), float(margin), split_points), len(poses)
    step, hits = per_call if split_points else len(devices) * per_call, []
    for start in range(0, G, step):  # dispatched one after the other, read back together
        rows = slice(start, start + step)
        hits.append(kernel(grids, pad_rows(poses[rows], step, np.eye(4)), pad_rows(widths[rows], step, 0.0),
                           np.arange(step) < G - start, points, point_valid))
    return np.concatenate([np.asarray(hit).any(axis=0) if split_points else np.asarray(hit) for hit in hits])[:G]


def warp_mask(warp_grippers: list, cloud, poses, widths, margin: float) -> np.ndarray:
    """``(G,)`` bool with the grasps split evenly over ``warp_grippers`` (one ``WarpGripper`` per device),
    each checking its share against ``cloud`` (a ``PointCloud``) from its own thread."""
    shares = np.array_split(np.arange(len(poses)), len(warp_grippers))

    def check(warp, rows):
        if not len(rows):
            return np.zeros(0, bool)
        return warp.collision_mask(poses[rows], widths[rows], cloud.warp_scene(warp, warp.mask_scene), margin)

    with ThreadPoolExecutor(len(warp_grippers)) as pool:
        return np.concatenate(list(pool.map(check, warp_grippers, shares)))
