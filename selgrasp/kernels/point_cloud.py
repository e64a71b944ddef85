"""A scene cloud prepared once for many collision checks: ``PointCloud(points)``.

``check_collisions`` and ``penetration_cost`` take one wherever they take points: it is validated when made,
and the copies each backend needs (the JAX kernels' padded float32 array on the default device, the Warp
kernels' buckets or tiles on a Warp device) are made on first use and kept. A planner that checks several
batches of grasps against one cloud (stages 11 and 13) makes it once.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..shapes import pad_rows, padded_size
from ..transforms import check_points


class PointCloud:
    """Scene points for the collision checks.

    points: ``(N, 3)`` in the frame of the grasp poses they are checked with (the world frame of
            ``check_collisions``), metres, finite and within ``transforms.COORDINATE_LIMIT``; N may be 0.
            Kept as float64 (``.points``), read-only.
    """

    def __init__(self, points):
        if isinstance(points, PointCloud):
            raise TypeError("points: already a PointCloud (pass it as it is)")
        self.points = check_points(points)
        self.points.flags.writeable = False  # the copies below are made from it once
        self._jax: dict = {}
        self._warp: dict = {}

    def __len__(self) -> int:
        return len(self.points)

    def __repr__(self) -> str:
        return f"PointCloud({len(self)} points)"

    def jax_arrays(self, sharding=None, parts: int = 1) -> tuple:
        """``(points (N_pad, 3) float32, valid (N_pad,) bool)`` JAX arrays: padded with zeros to a bucket of
        sizes (``shapes.padded_size``, two per octave; then to a multiple of ``parts``) so that clouds of similar
        size share a compiled kernel; on JAX's default device, or as ``sharding`` places them (a
        ``jax.sharding.Sharding``: the devices of a sharded check, ``parts`` the shares it splits them in);
        made on the first call for each."""
        if (sharding, parts) not in self._jax:
            n_pad = -(-padded_size(len(self), per_octave=2) // parts) * parts
            arrays = pad_rows(self.points.astype(np.float32), n_pad, 0.0), np.arange(n_pad) < len(self)
            self._jax[sharding, parts] = tuple(jnp.asarray(a) if sharding is None else jax.device_put(a, sharding)
                                               for a in arrays)
        return self._jax[sharding, parts]

    def warp_scene(self, warp_gripper, kind: str):
        """The points as ``warp_gripper`` (a ``_collision_warp_gripper.WarpGripper``) walks them, ``kind``
        "tiles" or "buckets", on its device; made on the first call per gripper and kind (N >= 1)."""
        key = (id(warp_gripper), kind)
        if key not in self._warp:  # the gripper is kept with its scene: its id stays its own
            self._warp[key] = (warp_gripper, warp_gripper.scene(self.points, kind))
        return self._warp[key][1]


def as_point_cloud(points) -> PointCloud:
    """``points`` itself when a ``PointCloud``, else a new one of ``(N, 3)`` points (validated)."""
    return points if isinstance(points, PointCloud) else PointCloud(points)
