"""Typed containers (JAX pytrees: NamedTuples of arrays) shared by the kernels.

Frames: the grasp frame has its origin at the gripper base (mount face), +z approach, +x closing axis.
The finger frame has its origin on the inner (closing) face of the +x finger; finger geometry lies at
x >= 0 there. The -x finger is the mirror image (x -> -x) of the +x finger.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

WIDTH_ROUNDING = 1e-6  # m: a width (or margin) this close outside its range is rounding (GripperModel.check_width)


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


class Grasps(NamedTuple):
    """A fixed-size batch of candidate grasps (slots with ``valid = False`` are padding or rejected).

    poses:  (G, 4, 4) T_frame_grasp (grasp frame: origin at the gripper base, +z approach, +x closing), m
    widths: (G,) opening between the pads, metres
    scores: (G,) quality in [0, 1], higher is better
    valid:  (G,) bool
    rejected: (G,) int8, why the generator left each slot invalid: an index into ``GENERATOR_REJECTIONS`` (0:
            valid); None when the generator gives no reasons
    priority: (G,) the order among the grasps that pass every stage, higher first (stage 10 thresholds
            ``scores``, not this); None: by ``scores``
    tier:   (G,) int8, the pipeline tries every surviving grasp of a lower tier before any of a higher one
            (``models.combined``: 0 the first generator's, 1 the second's); None: all one tier
    """

    poses: np.ndarray
    widths: np.ndarray
    scores: np.ndarray
    valid: np.ndarray
    rejected: np.ndarray | None = None
    priority: np.ndarray | None = None
    tier: np.ndarray | None = None

    def ranking_key(self) -> np.ndarray:
        """``(G,)`` the survivors' order within a tier, higher first: ``priority``, else ``scores``."""
        return np.asarray(self.scores if self.priority is None else self.priority)

    def tiers(self) -> np.ndarray:
        """``(G,)`` int: ``tier``, else zeros."""
        return np.zeros(len(self.valid), int) if self.tier is None else np.asarray(self.tier, int)


GENERATOR_REJECTIONS = ("valid", "no contact pair under the pads", "wider than the gripper opens",
                        "contacts outside the friction cone", "not generated")


class Observation(NamedTuple):
    """One RGB-D capture (paper stage 2), colour and depth registered to the same pixels.

    rgb:   (H, W, 3) uint8
    depth: (H, W) float32 metres along the optical axis, 0 = no measurement
    K:     (3, 3) pinhole intrinsics [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], pixels
    mask:  (H, W) bool, the target object's pixels (paper stage 3), or None
    """

    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    mask: np.ndarray | None = None
