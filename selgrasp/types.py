"""Typed containers (JAX pytrees: NamedTuples of arrays) shared by the kernels.

Frames: the grasp frame has its origin at the gripper base (mount face), +z approach, +x closing axis.
The finger frame has its origin on the inner (closing) face of the +x finger; finger geometry lies at
x >= 0 there. The -x finger is the mirror image (x -> -x) of the +x finger.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class SDFGrid(NamedTuple):
    """Signed distance sampled on a regular grid (metres; negative inside the geometry).

    values:     (Dx, Dy, Dz) float16 or float32, value at node (i, j, k) = sdf(origin + (i, j, k) * voxel_size)
    origin:     (3,) position of node (0, 0, 0) in the grid's frame, metres
    voxel_size: () node spacing, metres

    Outside the grid box the lookup returns the value at the nearest point of the box plus the distance to
    it; the box leaves a band of free space around the geometry, so such points are correctly "far".
    """

    values: np.ndarray
    origin: np.ndarray
    voxel_size: np.ndarray


class GripperSDF(NamedTuple):
    """Everything a collision kernel needs about one gripper.

    fixed:          SDFGrid of the parts that do not move with the opening, in the grasp frame
    finger:         SDFGrid of one (+x) finger in the finger frame; a constant "far" grid when it has none
    finger_offsets: (K, 3) origin of the +x finger frame in the grasp frame at K widths evenly spaced over
                    [0, max_width] (linearly interpolated in between), metres
    max_width:      () largest opening, metres
    band:           () free space kept around the geometry inside each grid: the largest usable margin, m
    """

    fixed: SDFGrid
    finger: SDFGrid
    finger_offsets: np.ndarray
    max_width: np.ndarray
    band: np.ndarray
