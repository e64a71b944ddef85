"""A weight-free segmenter: the large planes of the depth image (bed, walls, table: within their own scatter,
and what lies behind them) are background, the rest splits into instances where neighbouring pixels jump apart
in depth; a piece seen inside another (a cup's inner bottom) joins it. Pieces are found among the pixels that
stand clearly above the support and then grown down to it, so that a low bridge (the smeared depth at two
objects' feet, a strip of table left by the plane's fit) does not join two objects. Objects in contact above
that height (a mug against a bottle, a can standing on a tin) stay one instance: on real D435 frames their depth
runs on smoothly across the contact, and colour edges alone neither close around an object nor stop inside a
printed one; that needs a learned segmenter.

    instances = GeometricSegmenter()(rgb, depth, K)
    target = instances.masks[select_instance(instances, pixel=(u, v))]    # or selection.select_at_pixel
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage

from ...kernels.backproject import backproject
from ...kernels.plane_fit import ransac_plane
from .protocol import Instances, instances_from_masks

PARALLEL = float(np.cos(np.radians(10.0)))  # planes within 10 degrees of each other are parallel


@dataclasses.dataclass(frozen=True)
class GeometricConfig:
    """min_depth / max_depth: valid depth, m; plane_tolerance: points within this of a background plane's fit
    are on it, m (at least; the plane's own scatter, 3 robust sigmas, up to max_plane_tolerance, where the
    sensor is noisier); max_planes: planes removed at most, largest first, each only if it holds at least
    min_plane_fraction of the valid pixels, reaches the image border (an object's own faces do not) and either
    holds large_plane_fraction of the pixels, parallels a plane already removed or does not hide what surrounds
    it (a box's face, cut by the border, lies in front of its surroundings; a wall has objects in front of it);
    the points behind (below) the first such plane are background too (the floor beyond a table, its legs);
    ransac_iterations / ransac_points: the plane fit's hypotheses and the points it scores them on;
    edge_distance: neighbouring pixels farther apart than this (3D, m) belong to different instances;
    core_height: pieces are found among the pixels at least this high above the first plane (m), then grown
    down to it over at most grow_pixels linked neighbours; what that leaves forms pieces of its own (an object
    lower than core_height). An object whose taller parts join only through parts lower than this splits (heights
    from the bed would split the printed parts lying on it; the first plane found there lies below the bed, and
    on the real tables it is the table's, or the floor's under a small table, where the cut then does not help);
    min_pixels: smaller pieces are dropped (noise); seed: the fit's random seed. A piece the image shows inside
    another (a cup's inner bottom inside its rim) that does not rise above it is part of it."""

    min_depth: float = 0.15
    max_depth: float = 1.5
    plane_tolerance: float = 0.003
    max_plane_tolerance: float = 0.012
    max_planes: int = 6
    min_plane_fraction: float = 0.05
    large_plane_fraction: float = 0.2
    ransac_iterations: int = 200
    ransac_points: int = 4000
    edge_distance: float = 0.01
    core_height: float = 0.015
    grow_pixels: int = 12
    min_pixels: int = 200
    seed: int = 0

    def __post_init__(self):
        for name in ("plane_tolerance", "edge_distance", "ransac_iterations", "ransac_points", "min_pixels"):
            if not getattr(self, name) > 0:
                raise ValueError(f"segmentation.{name}: expected > 0, got {getattr(self, name)!r}")
        for name in ("core_height", "grow_pixels"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"segmentation.{name}: expected >= 0, got {getattr(self, name)!r}")
        if not 0 <= self.min_depth < self.max_depth:
            raise ValueError(f"segmentation.min_depth / max_depth: expected 0 <= min < max, got {self.min_depth!r} "
                             f"and {self.max_depth!r}")


class GeometricSegmenter:
    """A ``Segmenter`` without weights (see the module docstring); labels "object", scores 1."""

    def __init__(self, config: GeometricConfig | None = None):
        self.config = config or GeometricConfig()

    def __call__(self, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray) -> Instances:
        depth, K = np.asarray(depth, np.float64), np.asarray(K, np.float64)
        if depth.ndim != 2 or depth.size == 0:
            raise ValueError(f"depth: expected (H, W) metres with H, W >= 1, got shape {depth.shape}")
        if rgb is not None and np.asarray(rgb).shape[:2] != depth.shape:
            raise ValueError(f"rgb: expected the depth's {depth.shape[1]}x{depth.shape[0]} pixels, got shape "
                             f"{np.asarray(rgb).shape}")
        if K.shape != (3, 3):
            raise ValueError(f"K: expected (3, 3), got shape {K.shape}")
        c = self.config
        points, valid = backproject(depth, K, min_depth=c.min_depth, max_depth=c.max_depth)
        points = np.asarray(points, np.float64).reshape(*depth.shape, 3)
        valid = np.asarray(valid).reshape(depth.shape)
        background, heights = self.planes(points, valid)
        foreground = valid & ~background
        links = _links(points, foreground, c.edge_distance)
        pieces = _split_at_depth_jumps(foreground & (heights >= c.core_height), links)
        pieces = _grow(pieces, foreground, links, c.grow_pixels)
        low = _split_at_depth_jumps(foreground & (pieces == 0), links)
        pieces = _merge_enclosed(np.where(low > 0, low + pieces.max(), pieces), heights)
        sizes = np.bincount(pieces.ravel())[1:]
        keep = np.flatnonzero(sizes >= c.min_pixels)
        keep = keep[np.argsort(-sizes[keep], kind="stable")] + 1  # largest first
        return instances_from_masks(pieces[None] == keep[:, None, None], ["object"] * len(keep), np.ones(len(keep)))

    def planes(self, points: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(H, W)`` bool: the pixels on (or behind) the large planes of ``points (H, W, 3)`` (camera frame,
        m); and ``(H, W)`` each pixel's height above the first such plane, m (0 without one)."""
        c = self.config
        rng = np.random.default_rng(c.seed)
        background, faces = np.zeros(valid.shape, bool), np.zeros(valid.shape, bool)
        heights, normals = None, []
        for _ in range(c.max_planes):
            left = valid & ~background & ~faces
            if left.sum() < max(3, c.min_plane_fraction * valid.sum()):
                break
            fit_tolerance = max(c.plane_tolerance, c.max_plane_tolerance / 2)
            normal, offset, _ = ransac_plane(points[left], rng, fit_tolerance, c.ransac_iterations, c.ransac_points)
            height = np.where(valid, points @ normal + offset, np.inf)
            near = np.abs(height[left]) < fit_tolerance
            if near.sum() < c.min_plane_fraction * valid.sum():
                break
            scatter = 1.4826 * np.median(np.abs(height[left][near]))
            tolerance = np.clip(3 * scatter, c.plane_tolerance, c.max_plane_tolerance)
            on = valid & (np.abs(height) < tolerance)
            if not (on[0].any() or on[-1].any() or on[:, 0].any() or on[:, -1].any()):
                break  # an object's face in the middle of the view, not the bed, a wall or the table
            platform = any(abs(normal @ n) > PARALLEL for n in normals)  # a bed on a table, a table on a floor
            if ((on & left).sum() < c.large_plane_fraction * valid.sum() and not platform
                    and _in_front(height, valid, on, tolerance)):
                faces |= on & left  # a box's face (what lies around it lies behind it), though cut by the border
                continue
            first = heights is None  # what lies behind (below) the first plane is background too
            background |= on | (valid & (height < 0) & first)
            heights = height if heights is None else heights
            normals.append(normal)
        return background, np.zeros(valid.shape) if heights is None else np.where(valid, heights, 0.0)


def _in_front(height: np.ndarray, valid: np.ndarray, on: np.ndarray, tolerance: float, ring: int = 3) -> bool:
    """True when most of what surrounds the plane's pixels ``on`` in the image (``ring`` pixels around, off it
    by more than ``tolerance``) lies behind it (``height`` < 0): the plane occludes its surroundings, as an
    object's face does; a wall or a bed has objects in front of it."""
    around = ndimage.binary_dilation(on, iterations=ring) & ~on & valid & (np.abs(height) > tolerance)
    return bool(around.any() and (height[around] < 0).mean() > 0.5)


def _merge_enclosed(pieces: np.ndarray, heights: np.ndarray) -> np.ndarray:
    """``pieces`` with each piece that lies inside another's outline in the image (holes filled) and rises no
    higher above the support than that piece merged into it."""
    labels = pieces.copy()
    count = int(pieces.max())
    objects = ndimage.find_objects(pieces)
    top = ndimage.maximum(heights, pieces, index=np.arange(1, count + 1)) if count else []
    for outer in range(1, count + 1):
        box = objects[outer - 1]
        if box is None:
            continue
        filled = ndimage.binary_fill_holes(pieces[box] == outer)
        inside = np.unique(pieces[box][filled & (pieces[box] != outer) & (pieces[box] > 0)])
        for inner in inside:
            if top[inner - 1] <= top[outer - 1] and np.all(filled[pieces[box] == inner]):
                labels[labels == inner] = labels[box][pieces[box] == outer][0]
    return labels


SHIFTS = ((0, 1), (0, -1), (1, 0), (-1, 0))  # (dv, du) to the 4 neighbours


def _links(points: np.ndarray, foreground: np.ndarray, edge_distance: float) -> list[np.ndarray]:
    """Per neighbour of ``SHIFTS``: ``(H, W)`` bool, the pixel and that neighbour both in ``foreground`` and
    closer than ``edge_distance`` m in ``points (H, W, 3)`` (no neighbour beyond the image border)."""
    links = []
    for dv, du in SHIFTS:
        beyond = np.zeros(foreground.shape, bool)
        if dv:
            beyond[-1 if dv > 0 else 0, :] = True
        else:
            beyond[:, -1 if du > 0 else 0] = True
        gap = np.linalg.norm(points - np.roll(points, (-dv, -du), axis=(0, 1)), axis=-1)
        links.append(foreground & np.roll(foreground, (-dv, -du), axis=(0, 1)) & ~beyond & (gap < edge_distance))
    return links


def _split_at_depth_jumps(region: np.ndarray, links: list[np.ndarray]) -> np.ndarray:
    """``(H, W)`` int labels (0 = none) of ``region``'s 4-connected pieces, neighbours joined only where
    ``links`` (``_links``) does. Pixels at a jump (some neighbour in the region, not linked) are labelled after
    the pieces, from a linked neighbour, so that the occluding contours stay in the masks."""
    linked = sum(ok & np.roll(region, (-dv, -du), axis=(0, 1)) for (dv, du), ok in zip(SHIFTS, links, strict=True))
    neighbours = ndimage.correlate(region.astype(int), [[0, 1, 0], [1, 0, 1], [0, 1, 0]], mode="constant")
    at_jump = region & (linked < neighbours)
    pieces, _ = ndimage.label(region & ~at_jump)
    return _grow(pieces, region, links, 1)


def _grow(labels: np.ndarray, region: np.ndarray, links: list[np.ndarray], steps: int) -> np.ndarray:
    """``labels`` spread over the unlabelled pixels of ``region``, ``steps`` linked neighbours at most."""
    for _ in range(steps):
        grown = labels.copy()
        for (dv, du), ok in zip(SHIFTS, links, strict=True):
            neighbour = np.roll(labels, (-dv, -du), axis=(0, 1))
            grown = np.where((grown == 0) & region & ok & (neighbour > 0), neighbour, grown)
        if np.array_equal(grown, labels):
            break
        labels = grown
    return labels
