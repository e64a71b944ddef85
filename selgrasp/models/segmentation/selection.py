"""The object under a pixel (``selgrasp plan --target-pixel u,v``), with the checks that keep a wrong selection
from being planned on silently.

    selection = select_at_pixel(observation, (u, v))      # selection.mask (H, W) bool
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import ndimage

from ...kernels.backproject import backproject
from ...types import Observation
from .geometric import GeometricSegmenter
from .protocol import Instances, Segmenter, select_instance

MIN_POINTS = 200  # fewer valid-depth pixels than this: noise or a sliver, not an object to plan on
MAX_SPANS = 3.0  # a selection wider than this many gripper openings is several objects or the background
BORDER_SHARE = 0.3  # a selection with more of its outline on the image border is cut off by the frame


class Selection(NamedTuple):
    """mask: (H, W) bool, the selected object; index: its row in ``instances`` (every object found, best
    first); extent: the largest side of its points' box, m; warnings: what makes it doubtful (empty if
    nothing)."""

    mask: np.ndarray
    index: int
    instances: Instances
    extent: float
    warnings: tuple[str, ...]


def select_at_pixel(observation: Observation, pixel, segmenter: Segmenter | None = None,
                    max_width: float = 0.14) -> Selection:
    """The instance of ``segmenter`` (default ``GeometricSegmenter()``) at (or nearest) ``pixel`` = (u, v)
    (column, row) of ``observation`` (rgb, depth in m, K). Raises ValueError when the selection cannot be an
    object to grasp: fewer than ``MIN_POINTS`` pixels with depth, or wider than ``MAX_SPANS`` x ``max_width``
    (the gripper's largest opening, m); warns (``Selection.warnings``) when it touches the image border over
    more than ``BORDER_SHARE`` of its outline."""
    segmenter = segmenter or GeometricSegmenter()
    instances = segmenter(observation.rgb, observation.depth, observation.K)
    index = select_instance(instances, pixel)
    mask = np.asarray(instances.masks[index], bool)
    u, v = (float(x) for x in pixel)
    where = f"--target-pixel {u:g},{v:g}"
    points, valid = backproject(observation.depth, observation.K, mask)
    points = np.asarray(points)[np.asarray(valid)]
    if len(points) < MIN_POINTS:
        raise ValueError(f"{where}: the object there has {len(points)} pixels with depth (expected at least "
                         f"{MIN_POINTS}): too small or too far to grasp; pick a pixel on the object's middle")
    low, high = np.percentile(points, [1, 99], axis=0)
    extent = float(np.max(high - low))
    if extent > MAX_SPANS * max_width:
        raise ValueError(f"{where}: the selection spans {extent:.2f} m, more than {MAX_SPANS:g} x the gripper's "
                         f"{max_width:.3f} m opening: it is several objects or the background, not one object; "
                         "pick another pixel or give --mask")
    warnings = []
    border = _border_share(mask)
    if border > BORDER_SHARE:
        warnings.append(f"{where}: {100 * border:.0f} % of the selection's outline lies on the image border: the "
                        "object is cut off by the frame, its grasps may miss")
    return Selection(mask, index, instances, extent, tuple(warnings))


def _border_share(mask: np.ndarray) -> float:
    """The share of the mask's outline pixels (4-neighbour erosion; beyond the image counts as outside) that lie
    on the image border."""
    outline = mask & ~ndimage.binary_erosion(mask)
    inside = np.zeros_like(mask)
    inside[1:-1, 1:-1] = True
    return float((outline & ~inside).sum() / max(outline.sum(), 1))
