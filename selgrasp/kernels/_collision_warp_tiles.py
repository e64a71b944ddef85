"""A Warp collision check for GPUs: one thread per (grasp, tile of points), a cheap tile test first.

The scene's points are sorted along a Morton curve and cut into tiles of ``TILE`` consecutive points, each
with a bounding sphere (``SceneTiles``, built on the device). Thread ``(g, t)`` bounds the gripper's distance
over tile t's sphere from one look-up per grid: with ``c`` the sphere's centre projected onto a grid's box
and ``L`` the grid look-up's Lipschitz constant, every point of the sphere inside the box is at least
``f(c) - L r`` away (outside the box a point is at least the band away). Only a tile that may hit is walked,
point by point, with the exact look-ups, stopping at the grasp's first hit (its own or another thread's).
Work is uniform across threads and a tile's points are read together: the layout a GPU wants, unlike the
per-sphere bucket walks of ``_collision_warp.collide``.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ._collision_warp import Gripper, distance, finger_origin, grid_value, to_grasp

TILE = 8  # points per tile (8, 16, 32 on an H100 at 10k x 10k: 1.18, 1.29, 1.45 ms)


@wp.struct
class Tiles:
    """Scene points in Morton order and their tiles' bounding spheres (see ``SceneTiles``)."""

    points: wp.array(dtype=wp.vec3)             # (N,) world, metres, in Morton order
    spheres: wp.array(dtype=wp.vec4)            # (ceil(N / TILE),) centre, radius; metres
    n: int


@wp.func
def spread_bits(v: int) -> int:
    """The low 10 bits of ``v`` spread to every third bit."""
    x = v & 1023
    x = (x | (x << 16)) & 0x030000FF
    x = (x | (x << 8)) & 0x0300F00F
    x = (x | (x << 4)) & 0x030C30C3
    x = (x | (x << 2)) & 0x09249249
    return x


@wp.kernel
def morton_keys(points: wp.array(dtype=wp.vec3), origin: wp.vec3, cell: float,
                keys: wp.array(dtype=wp.int32), ids: wp.array(dtype=wp.int32)):
    i = wp.tid()
    u = (points[i] - origin) / cell
    x = wp.clamp(int(u[0]), 0, 1023)
    y = wp.clamp(int(u[1]), 0, 1023)
    z = wp.clamp(int(u[2]), 0, 1023)
    keys[i] = spread_bits(x) | (spread_bits(y) << 1) | (spread_bits(z) << 2)
    ids[i] = i


@wp.kernel
def tile_spheres(points: wp.array(dtype=wp.vec3), ids: wp.array(dtype=wp.int32), n: int,
                 sorted_points: wp.array(dtype=wp.vec3), spheres: wp.array(dtype=wp.vec4)):
    """One thread per tile: gathers its points into Morton order and encloses them."""
    t = wp.tid()
    start = t * TILE
    end = wp.min(start + TILE, n)
    lo = points[ids[start]]
    hi = lo
    for k in range(start, end):
        p = points[ids[k]]
        sorted_points[k] = p
        lo = wp.min(lo, p)
        hi = wp.max(hi, p)
    c = (lo + hi) * 0.5
    r = float(0.0)  # noqa: UP018 (Warp: a dynamic variable)
    for k in range(start, end):
        r = wp.max(r, wp.length(sorted_points[k] - c))
    spheres[t] = wp.vec4(c[0], c[1], c[2], r * 1.0001 + 1e-7)  # float32 rounding


@wp.func
def grid_may_hit(values: wp.array3d(dtype=wp.float16), origin: wp.vec3, h: float, lip: float, c: wp.vec3,
                 r: float, margin: float) -> bool:
    """Whether a point of the sphere (grid-frame centre ``c``, radius ``r``) can be closer than ``margin``."""
    hi = origin + wp.vec3(float(values.shape[0] - 1), float(values.shape[1] - 1), float(values.shape[2] - 1)) * h
    q = wp.vec3(wp.clamp(c[0], origin[0], hi[0]), wp.clamp(c[1], origin[1], hi[1]), wp.clamp(c[2], origin[2], hi[2]))
    if wp.length(c - q) > r:  # the sphere misses the box
        return False
    return grid_value(values, origin, h, q) - lip * r < margin


@wp.kernel
def collide_tiles(
    # inputs
    poses: wp.array(dtype=wp.mat44),            # (G,) T_world_grasp
    widths: wp.array(dtype=float),              # (G,) metres
    tiles: Tiles,
    grip: Gripper,
    lips: wp.vec2,                              # Lipschitz constants of the fixed and the finger grid
    margin: float,
    # outputs (pre-zeroed)
    hit: wp.array(dtype=wp.int32),              # (G,) 1 = collides
):
    tid = wp.tid()
    n_tiles = tiles.spheres.shape[0]
    g = tid / n_tiles
    if hit[g] != 0:
        return
    t = tid - g * n_tiles
    T = poses[g]
    offset = finger_origin(grip.table, grip.max_width, widths[g])
    s = tiles.spheres[t]
    c = to_grasp(T, wp.vec3(s[0], s[1], s[2]))  # a rotation keeps the radius
    may = grid_may_hit(grip.fixed, grip.fixed_origin, grip.fixed_h, lips[0], c, s[3], margin)
    if not may:
        may = grid_may_hit(grip.finger, grip.finger_origin, grip.finger_h, lips[1], c - offset, s[3], margin)
    if not may:
        may = grid_may_hit(grip.finger, grip.finger_origin, grip.finger_h, lips[1],
                           wp.vec3(-c[0], c[1], c[2]) - offset, s[3], margin)
    if not may:
        return
    for k in range(t * TILE, wp.min(t * TILE + TILE, tiles.n)):
        if hit[g] != 0:
            return
        if distance(grip, offset, to_grasp(T, tiles.points[k])) < margin:
            hit[g] = 1
            return


class SceneTiles:
    """Scene points sorted along a Morton curve over their bounds and cut into tiles (one build per cloud)."""

    def __init__(self, points: wp.array, bounds: tuple[np.ndarray, np.ndarray], device: str):
        lo, hi = (np.asarray(b, np.float64) for b in bounds)
        n = len(points)
        keys = wp.empty(2 * n, dtype=wp.int32, device=device)  # radix sort needs 2N
        ids = wp.empty(2 * n, dtype=wp.int32, device=device)
        cell = float(max(np.max(hi - lo), 1e-6) / 1023.0)
        wp.launch(morton_keys, dim=n, device=device, inputs=[points, wp.vec3(*lo.astype(np.float32)), cell],
                  outputs=[keys, ids])
        wp.utils.radix_sort_pairs(keys, ids, n)
        self.points = wp.empty(n, dtype=wp.vec3, device=device)
        self.spheres = wp.empty(-(-n // TILE), dtype=wp.vec4, device=device)
        wp.launch(tile_spheres, dim=len(self.spheres), device=device, inputs=[points, ids, n],
                  outputs=[self.points, self.spheres])

    def struct(self) -> Tiles:
        tiles = Tiles()
        tiles.points, tiles.spheres, tiles.n = self.points, self.spheres, len(self.points)
        return tiles
