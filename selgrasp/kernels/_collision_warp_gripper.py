"""A gripper resident on one Warp device (``WarpGripper``): its grids and covering spheres, the scene
structures its kernels walk (``_collision_warp.SceneBuckets``, ``_collision_warp_tiles.SceneTiles``), and the
launches of ``_collision_warp``'s kernels and the tiles'."""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import warp as wp

from ..types import GripperSDF
from . import _collision_warp
from ._collision_warp import Gripper, SceneBuckets, collide, penetration
from .sdf_build import covering_spheres
from .sdf_grid import lipschitz

_MIN_CPU_CHUNK = 256  # grasps per CPU thread, at least


@functools.cache
def _cpu_threads() -> int:
    return max(1, len(os.sched_getaffinity(0)))


@functools.cache
def _cpu_pool() -> ThreadPoolExecutor:
    return ThreadPoolExecutor(_cpu_threads(), thread_name_prefix="selgrasp-warp")


# cube sides (fixed parts, finger) of the covering spheres per device kind, metres, and the bucket side as
# a fraction of the largest sphere radius: larger spheres mean fewer walks, smaller ones fewer wasted point
# tests (measured: benchmarks/pages/collision.md)
SPHERE_CUBES = {"cpu": (0.05, 0.025), "cuda": (0.05, 0.025)}
BUCKET_FRACTION = {"cpu": 1.0, "cuda": 0.5}  # best of bench_warp_variants (H100, 2026-12-13)


class WarpGripper:
    """A gripper's grids and covering spheres resident on one Warp device."""

    def __init__(self, sdf: GripperSDF, device: str, sphere_cubes: tuple[float, float] | None = None):
        self.device = device
        arr = functools.partial(wp.array, device=device)
        fixed_cube, finger_cube = sphere_cubes or SPHERE_CUBES[device.split(":")[0]]
        fixed_spheres = covering_spheres(sdf.fixed, fixed_cube)
        finger_spheres = covering_spheres(sdf.finger, finger_cube)  # none for the "far" grid of no finger
        self.spheres = arr(np.concatenate([fixed_spheres, finger_spheres]), dtype=wp.vec4)
        self.n_fixed, self.n_finger = len(fixed_spheres), len(finger_spheres)
        self.bucket_cell = BUCKET_FRACTION[device.split(":")[0]] * float(self.spheres.numpy()[:, 3].max())
        grip = Gripper()
        grip.fixed, grip.finger = (arr(np.ascontiguousarray(g.values, dtype=np.float16), dtype=wp.float16)
                                   for g in (sdf.fixed, sdf.finger))
        grip.fixed_origin, grip.finger_origin = (wp.vec3(*np.asarray(g.origin, np.float32))
                                                 for g in (sdf.fixed, sdf.finger))
        grip.fixed_h, grip.finger_h = float(sdf.fixed.voxel_size), float(sdf.finger.voxel_size)
        grip.table = arr(np.asarray(sdf.finger_offsets, np.float32), dtype=wp.vec3)
        grip.max_width = float(sdf.max_width)
        grip.spheres, grip.n_fixed, grip.n_finger = self.spheres, self.n_fixed, self.n_finger
        self.grip = grip
        from ._collision_warp_tiles import GRIP_DTYPES, grip_arrays

        lips = [lipschitz(sdf.fixed), lipschitz(sdf.finger)]
        self.tile_grip = [arr(a, dtype=d) for a, d in zip(grip_arrays(np, sdf, lips), GRIP_DTYPES, strict=True)]
        wp.load_module(_collision_warp, device=device)  # compile/load the kernels before any threaded launch

    def buckets(self, points: wp.array, bounds: tuple[np.ndarray, np.ndarray]) -> SceneBuckets:
        """Sort the scene ``points (N,) vec3`` (within ``bounds``, the (lo, hi) corners, metres) into buckets."""
        return SceneBuckets(points, self.bucket_cell, bounds, self.device)

    def tiles(self, points: wp.array, bounds: tuple[np.ndarray, np.ndarray], **sizes):
        """The scene ``points (N,) vec3`` (within ``bounds``) in Morton-ordered tiles, for ``collide_tiles``
        (``sizes``: ``tile``, ``group``, see ``SceneTiles``)."""
        from ._collision_warp_tiles import SceneTiles

        return SceneTiles(points, bounds, self.device, **sizes)

    def collide_tiles(self, poses: wp.array, widths: wp.array, tiles, margin: float, out: wp.array,
                      **options) -> wp.array:
        """``collide``'s verdicts (into ``out (G,) int32``, pre-zeroed) from the tiles' two passes
        (``_collision_warp_tiles.collide``; ``options``: ``pair_slots``)."""
        from ._collision_warp_tiles import collide as collide_tiles

        return collide_tiles(poses, widths, tiles, self.tile_grip, margin, out, self.device, **options)

    def launch(self, kernel, poses: wp.array, widths: wp.array, buckets: SceneBuckets, margin: float,
               out: wp.array) -> wp.array:
        """Launch ``kernel`` (``collide`` or ``penetration``) on device-resident arrays: poses ``(G,) mat44``
        T_world_grasp, widths ``(G,) float``, the scene's buckets, ``out (G,)`` pre-zeroed. Returns ``out``;
        nothing is synchronised."""
        wp.launch(kernel, dim=len(poses) * (self.n_fixed + 2 * self.n_finger), device=self.device,
                  inputs=[poses, widths, buckets.struct(), self.grip, float(margin)], outputs=[out])
        return out

    def collide(self, poses: wp.array, widths: wp.array, buckets: SceneBuckets, margin: float = 0.0) -> wp.array:
        """``(G,) int32`` Warp array, 1 = collides, for device-resident inputs (see ``launch``)."""
        out = wp.zeros(len(poses), dtype=wp.int32, device=self.device)
        return self.launch(collide, poses, widths, buckets, margin, out)

    def penetration(self, poses: wp.array, widths: wp.array, buckets: SceneBuckets,
                    margin: float = 0.0) -> wp.array:
        """``(G,) float32`` Warp array of penetration costs (m^2), for device-resident inputs."""
        out = wp.zeros(len(poses), dtype=float, device=self.device)
        return self.launch(penetration, poses, widths, buckets, margin, out)

    def scene(self, points: np.ndarray, kind: str):
        """The scene ``points (N >= 1, 3)`` (NumPy, metres) on this device, as ``kind`` says: "tiles" (for
        ``collide_tiles``) or "buckets" (``collide``, ``penetration``). ``collision_mask`` takes the kind
        ``mask_scene`` names; ``penetration_cost`` buckets."""
        points = np.ascontiguousarray(points, dtype=np.float32)
        on_device, bounds = wp.array(points, dtype=wp.vec3, device=self.device), (points.min(0), points.max(0))
        if kind not in ("tiles", "buckets"):
            raise ValueError(f"kind: expected 'tiles' or 'buckets', got {kind!r}")
        return self.tiles(on_device, bounds) if kind == "tiles" else self.buckets(on_device, bounds)

    @property
    def mask_scene(self) -> str:
        """The scene kind ``collision_mask`` takes: the tiles on CUDA (1.7-3x faster there,
        benchmarks/pages/collision.md), the bucket walks on the CPU."""
        return "tiles" if self.device.startswith("cuda") else "buckets"

    def _run(self, kernel, poses, widths, buckets: SceneBuckets, margin, out_dtype) -> np.ndarray:
        """NumPy in, NumPy out. On the CPU the grasps are split into one chunk per core (Warp runs a CPU
        launch on one thread and releases the GIL meanwhile)."""
        arr = functools.partial(wp.array, device=self.device)
        poses = np.ascontiguousarray(poses, dtype=np.float32)
        widths = np.ascontiguousarray(widths, dtype=np.float32)

        def run(chunk: slice) -> np.ndarray:
            out = wp.zeros(len(poses[chunk]), dtype=out_dtype, device=self.device)
            return self.launch(kernel, arr(poses[chunk], dtype=wp.mat44), arr(widths[chunk], dtype=float),
                               buckets, margin, out).numpy()

        if self.device != "cpu" or len(poses) < 2 * _MIN_CPU_CHUNK:
            return run(slice(None))
        step = -(-len(poses) // min(len(poses) // _MIN_CPU_CHUNK, _cpu_threads()))
        return np.concatenate(list(_cpu_pool().map(run, [slice(i, i + step) for i in range(0, len(poses), step)])))

    def collision_mask(self, poses, widths, scene, margin) -> np.ndarray:
        """NumPy ``(G,)`` bool; arguments as ``check_collisions`` (validated there), the points as
        ``scene(points, self.mask_scene)``."""
        if self.mask_scene == "tiles":
            out = wp.zeros(len(poses), dtype=wp.int32, device=self.device)
            return self.collide_tiles(wp.array(np.asarray(poses, np.float32), dtype=wp.mat44, device=self.device),
                                      wp.array(np.asarray(widths, np.float32), dtype=float, device=self.device),
                                      scene, margin, out).numpy().astype(bool)
        return self._run(collide, poses, widths, scene, margin, wp.int32).astype(bool)

    def penetration_cost(self, poses, widths, buckets: SceneBuckets, margin) -> np.ndarray:
        """NumPy ``(G,)`` float64 cost, as ``_collision_jax.penetration_cost`` (forward only); the points as
        ``scene(points, "buckets")``."""
        return self._run(penetration, poses, widths, buckets, margin, float).astype(np.float64)
