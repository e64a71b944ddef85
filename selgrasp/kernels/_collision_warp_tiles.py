"""A Warp collision check for GPUs in two passes over Morton-ordered tiles of points.

The scene's points are sorted along a Morton curve and cut into tiles of ``TILE`` consecutive points, and
the tiles into groups of ``GROUP``, each tile and group with a bounding sphere (``SceneTiles`` builds them
in Warp, ``jax_tiles`` inside a JAX program). A sphere is tested against a grasp by one look-up per grid:
with ``c`` its centre projected onto a grid's box and ``L`` the grid look-up's Lipschitz constant, every
point of the sphere inside the box is at least ``f(c) - L r`` away (outside the box at least the band).

1. ``collide_groups``: one thread per (grasp, group) tests the group's sphere; a pair that may hit is
   appended to a list of ``PAIR_SLOTS`` slots (past them, or with no list, it walks its tiles in place).
2. ``walk_pairs``: ``WALKERS`` threads share the listed pairs' tiles, one (pair, tile) at a time: the
   tile's sphere, then its points with the exact look-ups, stopping at the grasp's first hit.
Most pairs end after one test in the first pass and the second pass gives each thread a like share of
the rest: the layout a GPU wants, unlike the per-sphere bucket walks of ``_collision_warp.collide``.
Every argument is an array or a scalar, so the same kernels run inside ``jax.jit`` (``jax_collision_mask``).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ._collision_warp import finger_origin, grid_value, gripper_distance, to_grasp

# The defaults are the layout measured fastest on an H100 (benchmarks/pages/collision.md: one pass, tiles of 8, 1.39 ms
# at 10k x 10k); benchmarks/bench_warp_tiles.py times groups and the pair list against it.
TILE = 8  # points per tile
GROUP = 1  # tiles per group
PAIR_SLOTS = 0  # (grasp, group) pairs the first pass may list for the second (1 << 22: 32 MB); 0: no list
WALKERS = 1 << 18  # threads of the second pass (a full H100 holds 270k)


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
def gather(points: wp.array(dtype=wp.vec3), ids: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[i] = points[ids[i]]


@wp.kernel
def run_spheres(points: wp.array(dtype=wp.vec3), size: int, spheres: wp.array(dtype=wp.vec4)):
    """One thread per run of ``size`` consecutive points: a sphere enclosing them."""
    t = wp.tid()
    start = t * size
    end = wp.min(start + size, points.shape[0])
    lo = points[start]
    hi = lo
    for k in range(start, end):
        lo = wp.min(lo, points[k])
        hi = wp.max(hi, points[k])
    c = (lo + hi) * 0.5
    r = float(0.0)  # noqa: UP018 (Warp: a dynamic variable)
    for k in range(start, end):
        r = wp.max(r, wp.length(points[k] - c))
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


@wp.func
def sphere_may_hit(fixed: wp.array3d(dtype=wp.float16), finger: wp.array3d(dtype=wp.float16),
                   origins: wp.array(dtype=wp.vec3), voxels: wp.array(dtype=float), lips: wp.array(dtype=float),
                   T: wp.mat44, offset: wp.vec3, s: wp.vec4, margin: float) -> bool:
    """Whether a point of world sphere ``s`` can be closer than ``margin`` to the gripper at ``T``."""
    c = to_grasp(T, wp.vec3(s[0], s[1], s[2]))  # a rotation keeps the radius
    if grid_may_hit(fixed, origins[0], voxels[0], lips[0], c, s[3], margin):
        return True
    if grid_may_hit(finger, origins[1], voxels[1], lips[1], c - offset, s[3], margin):
        return True
    return grid_may_hit(finger, origins[1], voxels[1], lips[1], wp.vec3(-c[0], c[1], c[2]) - offset, s[3], margin)


@wp.func
def tile_hits(points: wp.array(dtype=wp.vec3), tiles: wp.array(dtype=wp.vec4), t: int, tile: int,
              fixed: wp.array3d(dtype=wp.float16), finger: wp.array3d(dtype=wp.float16),
              origins: wp.array(dtype=wp.vec3), voxels: wp.array(dtype=float), lips: wp.array(dtype=float),
              T: wp.mat44, offset: wp.vec3, margin: float, hit: wp.array(dtype=wp.int32), g: int) -> bool:
    """Whether tile ``t`` holds a point closer than ``margin`` (or another thread found grasp ``g``'s hit)."""
    if not sphere_may_hit(fixed, finger, origins, voxels, lips, T, offset, tiles[t], margin):
        return False
    for k in range(t * tile, wp.min(t * tile + tile, points.shape[0])):
        if hit[g] != 0:
            return True
        if gripper_distance(fixed, origins[0], voxels[0], finger, origins[1], voxels[1], offset,
                            to_grasp(T, points[k])) < margin:
            return True
    return False


@wp.kernel
def collide_groups(
    # inputs
    poses: wp.array(dtype=wp.mat44),            # (G,) T_world_grasp
    widths: wp.array(dtype=float),              # (G,) metres
    points: wp.array(dtype=wp.vec3),            # (N,) world, metres, Morton order
    tiles: wp.array(dtype=wp.vec4),             # (ceil(N / tile),) centre, radius; metres
    groups: wp.array(dtype=wp.vec4),            # (ceil(N / (tile * group)),)
    fixed: wp.array3d(dtype=wp.float16),        # grasp frame
    finger: wp.array3d(dtype=wp.float16),       # finger frame
    origins: wp.array(dtype=wp.vec3),           # (2,) the fixed and the finger grid's origins
    voxels: wp.array(dtype=float),              # (2,) their voxel sides
    lips: wp.array(dtype=float),                # (2,) their look-ups' Lipschitz constants
    table: wp.array(dtype=wp.vec3),             # (K,) finger offsets over [0, max_width]
    max_width: wp.array(dtype=float),           # (1,) metres
    margin: wp.array(dtype=float),              # (1,) metres
    tile: int,
    group: int,
    # in-out (zeros on entry)
    hit: wp.array(dtype=wp.int32),              # (G,) 1 = collides
    pairs: wp.array(dtype=wp.vec2i),            # (P,) (grasp, group) pairs for walk_pairs
    count: wp.array(dtype=wp.int32),            # (1,) pairs found (may exceed P)
):
    tid = wp.tid()
    g = tid / groups.shape[0]
    if hit[g] != 0:
        return
    j = tid - g * groups.shape[0]
    T = poses[g]
    offset = finger_origin(table, max_width[0], widths[g])
    if not sphere_may_hit(fixed, finger, origins, voxels, lips, T, offset, groups[j], margin[0]):
        return
    if count[0] < pairs.shape[0]:  # read first: the count stays far from overflow
        i = wp.atomic_add(count, 0, 1)
        if i < pairs.shape[0]:
            pairs[i] = wp.vec2i(g, j)
            return
    for t in range(j * group, wp.min(j * group + group, tiles.shape[0])):  # the list is full
        if tile_hits(points, tiles, t, tile, fixed, finger, origins, voxels, lips, T, offset, margin[0], hit, g):
            hit[g] = 1
            return


@wp.kernel
def walk_pairs(
    # inputs: as collide_groups, then
    poses: wp.array(dtype=wp.mat44),
    widths: wp.array(dtype=float),
    points: wp.array(dtype=wp.vec3),
    tiles: wp.array(dtype=wp.vec4),
    fixed: wp.array3d(dtype=wp.float16),
    finger: wp.array3d(dtype=wp.float16),
    origins: wp.array(dtype=wp.vec3),
    voxels: wp.array(dtype=float),
    lips: wp.array(dtype=float),
    table: wp.array(dtype=wp.vec3),
    max_width: wp.array(dtype=float),
    margin: wp.array(dtype=float),
    tile: int,
    group: int,
    walkers: int,                               # this launch's thread count
    pairs: wp.array(dtype=wp.vec2i),            # collide_groups' list
    count: wp.array(dtype=wp.int32),
    # in-out
    hit: wp.array(dtype=wp.int32),
):
    """Thread ``w`` takes items ``w, w + walkers, ...`` of the listed pairs' tiles, pair-major."""
    items = wp.min(count[0], pairs.shape[0]) * group
    for item in range(wp.tid(), items, walkers):
        pair = pairs[item / group]
        g = pair[0]
        t = pair[1] * group + item % group
        if hit[g] == 0 and t < tiles.shape[0]:
            T = poses[g]
            offset = finger_origin(table, max_width[0], widths[g])
            if tile_hits(points, tiles, t, tile, fixed, finger, origins, voxels, lips, T, offset, margin[0], hit, g):
                hit[g] = 1


class SceneTiles:
    """Scene points sorted along a Morton curve over their bounds, cut into tiles and groups of tiles, with
    their bounding spheres (one build per cloud, on the device)."""

    def __init__(self, points: wp.array, bounds: tuple[np.ndarray, np.ndarray], device: str,
                 tile: int = TILE, group: int = GROUP):
        lo, hi = (np.asarray(b, np.float64) for b in bounds)
        n = len(points)
        keys = wp.empty(2 * n, dtype=wp.int32, device=device)  # radix sort needs 2N
        ids = wp.empty(2 * n, dtype=wp.int32, device=device)
        cell = float(max(np.max(hi - lo), 1e-6) / 1023.0)
        wp.launch(morton_keys, dim=n, device=device, inputs=[points, wp.vec3(*lo.astype(np.float32)), cell],
                  outputs=[keys, ids])
        wp.utils.radix_sort_pairs(keys, ids, n)
        self.points = wp.empty(n, dtype=wp.vec3, device=device)
        wp.launch(gather, dim=n, device=device, inputs=[points, ids], outputs=[self.points])
        self.tile, self.group = tile, group
        self.tiles, self.groups = (self._spheres(size, device) for size in (tile, tile * group))

    def _spheres(self, size: int, device: str) -> wp.array:
        spheres = wp.empty(-(-len(self.points) // size), dtype=wp.vec4, device=device)
        wp.launch(run_spheres, dim=len(spheres), device=device, inputs=[self.points, size], outputs=[spheres])
        return spheres


GRIP_DTYPES = (wp.float16, wp.float16, wp.vec3, float, float, wp.vec3, float)  # Warp's view of grip_arrays


def grip_arrays(xp, sdf, lips) -> list:
    """The gripper's arrays as the tile kernels take them, in NumPy or JAX (``xp``; traced ones too):
    fixed and finger grid values, ``(2, 3)`` their origins, ``(2,)`` voxel sides, ``(2,)`` look-up Lipschitz
    constants ``lips``, ``(K, 3)`` finger offsets, ``(1,)`` max width."""
    return [xp.asarray(sdf.fixed.values).astype(xp.float16), xp.asarray(sdf.finger.values).astype(xp.float16),
            xp.stack([xp.asarray(sdf.fixed.origin), xp.asarray(sdf.finger.origin)]).astype(xp.float32),
            xp.stack([xp.asarray(sdf.fixed.voxel_size), xp.asarray(sdf.finger.voxel_size)]).astype(xp.float32),
            xp.asarray(lips).astype(xp.float32), xp.asarray(sdf.finger_offsets).astype(xp.float32),
            xp.reshape(xp.asarray(sdf.max_width), (1,)).astype(xp.float32)]


def pair_list(n_grasps: int, n_groups: int, group: int, pair_slots: int) -> tuple[int, int, int]:
    """``(slots, first count, second-pass threads)`` of the first pass's list; with no list (``pair_slots``
    0) one slot and a count already past it, so that the first pass walks every pair it keeps."""
    if pair_slots <= 0:
        return 1, 1, 0
    slots = max(1, min(pair_slots, n_grasps * n_groups))
    return slots, 0, min(WALKERS, slots * group)


def collide(poses: wp.array, widths: wp.array, tiles: SceneTiles, grip: list, margin: float, out: wp.array,
            device: str, pair_slots: int = PAIR_SLOTS) -> wp.array:
    """Both passes on Warp arrays: ``poses (G,) mat44`` T_world_grasp, ``widths (G,)``, the scene's tiles,
    ``grip`` the gripper's arrays (``grip_arrays`` as ``GRIP_DTYPES``), ``out (G,) int32`` pre-zeroed;
    ``pair_slots`` the first pass's list (0: every pair walked in place). Returns ``out`` (1 = collides);
    nothing is synchronised."""
    G = len(poses)
    slots, first, walkers = pair_list(G, len(tiles.groups), tiles.group, pair_slots)
    pairs = wp.empty(slots, dtype=wp.vec2i, device=device)
    count = wp.full(1, first, dtype=wp.int32, device=device)
    shared = [tiles.points, tiles.tiles]
    scalars = [wp.full(1, float(margin), dtype=float, device=device), tiles.tile, tiles.group]
    wp.launch(collide_groups, dim=G * len(tiles.groups), device=device,
              inputs=[poses, widths, *shared, tiles.groups, *grip, *scalars], outputs=[out, pairs, count])
    if walkers:
        wp.launch(walk_pairs, dim=walkers, device=device,
                  inputs=[poses, widths, *shared, *grip, *scalars, walkers, pairs, count], outputs=[out])
    return out


def _jnp_spread_bits(v):
    x = v & 1023
    for shift, mask in ((16, 0x030000FF), (8, 0x0300F00F), (4, 0x030C30C3), (2, 0x09249249)):
        x = (x | (x << shift)) & mask
    return x


def jax_tiles(points, valid, tile: int = TILE, group: int = GROUP):
    """``SceneTiles`` inside a JAX program: ``points (N, 3)`` float32 world, ``valid (N,)`` bool. Returns the
    Morton-ordered points ``(M, 3)`` (M = N rounded up to whole groups; each invalid point replaced by the
    last valid one, which changes no verdict), tile spheres ``(M / tile, 4)``, group spheres and the number
    of valid points."""
    import jax.numpy as jnp

    M = -(-max(points.shape[0], 1) // (tile * group)) * (tile * group)
    points = jnp.concatenate([points, jnp.zeros((M - points.shape[0], 3), points.dtype)])
    valid = jnp.concatenate([valid, jnp.zeros(M - valid.shape[0], bool)])
    lo = jnp.where(valid[:, None], points, jnp.inf).min(axis=0)
    hi = jnp.where(valid[:, None], points, -jnp.inf).max(axis=0)
    lo, hi = jnp.where(hi >= lo, lo, 0.0), jnp.where(hi >= lo, hi, 0.0)  # no valid point: any order
    cell = jnp.maximum(jnp.max(hi - lo), 1e-6) / 1023.0
    u = jnp.clip(((points - lo) / cell).astype(jnp.int32), 0, 1023)
    keys = _jnp_spread_bits(u[:, 0]) | (_jnp_spread_bits(u[:, 1]) << 1) | (_jnp_spread_bits(u[:, 2]) << 2)
    order = jnp.argsort(jnp.where(valid, keys, jnp.iinfo(jnp.int32).max))  # the valid points first
    n_valid = valid.sum()
    points = points[order]
    points = jnp.where((jnp.arange(M) < n_valid)[:, None], points, points[jnp.maximum(n_valid - 1, 0)])

    def spheres(size):
        runs = points.reshape(-1, size, 3)
        c = (runs.min(axis=1) + runs.max(axis=1)) * 0.5
        r = jnp.linalg.norm(runs - c[:, None], axis=-1).max(axis=1) * 1.0001 + 1e-7
        return jnp.concatenate([c, r[:, None]], axis=1)

    return points, spheres(tile), spheres(tile * group), n_valid


def jax_collision_mask(grip: list, poses, widths, points, valid, margin: float):
    """Both passes inside a JAX program (Warp's ``jax_kernel``): ``grip`` the gripper's arrays
    (``grip_arrays(jnp, ...)``), ``poses (G, 4, 4)`` T_world_grasp, ``widths (G,)`` m, ``points (N, 3)`` world,
    m, ``valid (N,)`` bool, ``margin`` m, float32 JAX arrays. Returns ``(G,)`` bool."""
    import jax.numpy as jnp

    from ._collision_warp import jax_kernel

    G = poses.shape[0]
    X, tiles, groups, n_valid = jax_tiles(points, valid)
    slots, first, walkers = pair_list(G, groups.shape[0], GROUP, PAIR_SLOTS)
    scalars = (jnp.reshape(jnp.asarray(margin, jnp.float32), (1,)), TILE, GROUP)
    hit, pairs, count = jax_kernel(collide_groups, "hit", "pairs", "count")(
        poses, widths, X, tiles, groups, *grip, *scalars, jnp.zeros(G, jnp.int32), jnp.zeros((slots, 2), jnp.int32),
        jnp.full(1, first, jnp.int32), launch_dims=(G * groups.shape[0],))
    if walkers:
        (hit,) = jax_kernel(walk_pairs, "hit")(poses, widths, X, tiles, *grip, *scalars, walkers, pairs, count,
                                               hit, launch_dims=(walkers,))
    return (hit != 0) & (n_valid > 0)
