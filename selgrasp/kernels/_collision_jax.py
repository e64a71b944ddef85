"""JAX collision kernels: the source of truth. Pure, jit/vmap/grad compatible, static shapes.

Both kernels cull in three steps, so that the cost follows the pairs near a gripper, not G x N:
1. per grasp block (``lax.map``/``lax.scan`` over blocks, broadcasting inside; about ``block x N`` memory),
   keep the (grasp, point) pairs whose point lies in one of the grids' near boxes (``near_boxes``,
   ``_near_boxes``: a fused elementwise pass, no gathers); outside every box a point is at least the band away;
2. walk those pairs, a fixed number per loop step (``_walk``: their running count locates them), and bound
   each pair's distance from the grids' coarse bounds (``KernelGrids``: the least and greatest node value
   of each block of ``COARSE^3`` cells, one gather per grid): a pair whose upper bound is below the margin
   hits, one whose lower bound is not below it is free (and adds no cost);
3. evaluate the trilinear distance for the undecided pairs alone (a second walk inside the step).
``collision_mask`` first tests every ``EARLY_STRIDE``-th point, then all points for the grasps still free
(most colliding grasps are settled by the first pass). ``penetration_cost`` has its own reverse-mode rule
(``jax.custom_vjp``) that walks the same pairs, so ``jax.grad`` never keeps G x N intermediates; it is
first-order and reverse-mode only (no ``jax.jvp``/``jacfwd``, no second derivatives).
Padded grasps and points are excluded through ``grasp_valid`` / ``point_valid``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..types import GripperSDF, SDFGrid
from .sdf_grid import finger_offset, grid_box, gripper_distance, lipschitz

# grasp x point pairs per block: about 100 MB of temporaries on a CPU, 6 GB on a GPU (which needs them to fill)
_BLOCK_ELEMENTS = {"cpu": 1 << 20}
_BLOCK_ELEMENTS_ACCELERATOR = 1 << 26
_CHUNK_FRACTION = 64  # a loop step takes up to block x N / 64 of the pairs in the boxes
_EXACT_FRACTION = 4  # ... and evaluates the distance of up to a quarter of those per inner step
COARSE = 4  # cells per coarse block (each axis) of the bound grids
EARLY_STRIDE = 8  # collision_mask's first pass: every 8th point
_EARLY_MIN_POINTS = 512  # fewer points: one pass


class KernelGrids(NamedTuple):
    """A gripper's grids as the JAX kernels take them (``prepare``): the signed-distance grids; per grid,
    ``(cx, cy, cz, 2)`` the least and greatest node value over each block of ``COARSE^3`` cells, exact bounds
    of the trilinear lookup anywhere in the block (float16 values, as the grids'); and per grid ``(K, 2, 3)``
    boxes (grid frame, lowest and highest corner, metres) outside which its lookup is at least the band;
    ``(2,)`` the fixed and the finger grid's look-up Lipschitz constants (the Warp tiles' sphere test)."""

    sdf: GripperSDF
    fixed_bounds: jax.Array
    finger_bounds: jax.Array
    fixed_boxes: jax.Array
    finger_boxes: jax.Array
    lipschitz: jax.Array


def coarse_bounds(grid: SDFGrid) -> np.ndarray:
    """``(cx, cy, cz, 2)`` least and greatest node value of each ``COARSE^3`` block of the grid's cells (the
    nodes on the block's faces included: a lookup in the block interpolates between them)."""
    values = np.asarray(grid.values)
    blocks = [-(-(d - 1) // COARSE) for d in values.shape]
    values = np.pad(values, [(0, n * COARSE + 1 - d) for n, d in zip(blocks, values.shape, strict=True)], "edge")
    lo = hi = values
    for axis in range(3):  # windows of COARSE + 1 nodes, one every COARSE nodes
        take = (slice(None),) * axis + (slice(None, None, COARSE),)
        lo = np.lib.stride_tricks.sliding_window_view(lo, COARSE + 1, axis=axis)[take].min(axis=-1)
        hi = np.lib.stride_tricks.sliding_window_view(hi, COARSE + 1, axis=axis)[take].max(axis=-1)
    return np.stack([lo, hi], axis=-1)


def near_boxes(grid: SDFGrid, band: float, slabs: int = 3) -> np.ndarray:
    """``(K, 2, 3)`` boxes (grid frame, metres) holding every point whose lookup can be below ``band``: the
    nodes below it, grown by a voxel (a lookup interpolates the nodes of its cell). One box, or one per slab
    across the closing axis x when those leave out at least 5 % of it (a one-mesh hand: its fingers and palm,
    not the gap above the palm where the object lies; each box costs the dense pass a test); none for a grid
    that is far everywhere."""
    values = np.asarray(grid.values, np.float64)
    h, origin = float(grid.voxel_size), np.asarray(grid.origin, np.float64)

    def box(lo_x: int, hi_x: int) -> np.ndarray | None:
        near = np.argwhere(values[lo_x:hi_x + 1] < band) + [lo_x, 0, 0]
        if len(near) == 0:
            return None
        return origin + np.stack([near.min(axis=0) - 1, near.max(axis=0) + 1]) * h + [[-1e-6], [1e-6]]

    edges = np.linspace(0, values.shape[0] - 1, slabs + 1).round().astype(int)  # slabs share their edge nodes
    whole = [b for b in [box(0, values.shape[0] - 1)] if b is not None]
    parts = [b for b in (box(lo, hi) for lo, hi in zip(edges[:-1], edges[1:], strict=True)) if b is not None]
    volume = lambda boxes: sum(np.prod(b[1] - b[0]) for b in boxes)  # noqa: E731
    chosen = parts if volume(parts) < 0.95 * volume(whole) else whole
    return np.asarray(chosen, np.float32).reshape(-1, 2, 3)


def prepare(sdf: GripperSDF) -> KernelGrids:
    """The kernels' grids from a gripper's concrete (NumPy) grids, as JAX arrays."""
    grids = (sdf.fixed, sdf.finger)
    return KernelGrids(jax.tree_util.tree_map(jnp.asarray, sdf), *(jnp.asarray(coarse_bounds(g)) for g in grids),
                       *(jnp.asarray(near_boxes(g, float(sdf.band))) for g in grids),
                       jnp.asarray([lipschitz(g) for g in grids], jnp.float32))


def grasps_per_block(n_points: int) -> int:
    """How many grasps one block holds against ``n_points`` points on JAX's default backend (>= 1)."""
    pairs = _BLOCK_ELEMENTS.get(jax.default_backend(), _BLOCK_ELEMENTS_ACCELERATOR)
    return max(1, pairs // max(n_points, 1))


def _block_size(n_grasps: int, n_points: int) -> int:
    return max(1, min(n_grasps, grasps_per_block(n_points)))


def _blocks(poses, widths, n_points: int, *per_grasp):
    """``poses (G,4,4)``, ``widths (G,)`` and ``per_grasp`` ``(G,)`` arrays padded (identity, zeros) to whole
    blocks and reshaped ``(blocks, block, ...)``."""
    G = poses.shape[0]
    block = _block_size(G, n_points)
    pad = (-G) % block
    poses = jnp.concatenate([poses, jnp.broadcast_to(jnp.eye(4, dtype=poses.dtype), (pad, 4, 4))])
    rows = [jnp.concatenate([a, jnp.zeros(pad, a.dtype)]) for a in (widths, *per_grasp)]
    return poses.reshape(-1, block, 4, 4), *(a.reshape(-1, block) for a in rows)


def _per_grasp_blocks(per_block, poses, widths, n_points: int, *per_grasp):
    """``per_block(poses (B,4,4), widths (B,), *per_grasp (B,)) -> (B, ...)`` (an array or a tuple of arrays)
    over all G grasps in blocks; returns ``(G, ...)``. Padding grasps (identity, width 0) fill the last block."""
    G = poses.shape[0]
    out = jax.lax.map(lambda a: per_block(*a), _blocks(poses, widths, n_points, *per_grasp))
    return jax.tree_util.tree_map(lambda x: x.reshape(-1, *x.shape[2:])[:G], out)


def _distances(sdf: GripperSDF, poses, widths, points):
    """Signed distances ``(B, N)`` of world ``points`` (``(N, 3)`` shared, or ``(B, N, 3)`` one set per
    gripper) to grippers at ``poses (B, 4, 4)``."""
    points = points[None] if points.ndim == 2 else points
    p_grasp = jnp.einsum("bnj,bji->bni", points - poses[:, None, :3, 3], poses[:, :3, :3], precision="highest")
    return gripper_distance(jnp, sdf, p_grasp, widths, jnp.float32)


def _pair_distances(sdf: GripperSDF, poses, widths, points):
    """``(M,)`` signed distance of pair m's world point ``points[m]`` to the gripper at ``poses[m]``, ``widths[m]``."""
    return gripper_distance(jnp, sdf, _to_grasp(poses, points)[:, None], widths, jnp.float32)[:, 0]


def _to_grasp(poses, points):
    """``(M, 3)``: world ``points[m]`` in the frame of ``poses[m]`` (elementwise: no per-pair matrix products)."""
    d = points - poses[:, :3, 3]
    return jnp.stack([d[:, 0] * poses[:, 0, i] + d[:, 1] * poses[:, 1, i] + d[:, 2] * poses[:, 2, i]
                      for i in range(3)], axis=-1)


def _defaults(poses, points, grasp_valid, point_valid):
    G, N = poses.shape[0], points.shape[0]
    grasp_valid = jnp.ones(G, bool) if grasp_valid is None else jnp.asarray(grasp_valid, bool)
    point_valid = jnp.ones(N, bool) if point_valid is None else jnp.asarray(point_valid, bool)
    return grasp_valid, point_valid


def _in_boxes(boxes, x, y, z):
    """Bool, the shape of ``x``: grid-frame points ``(x, y, z)`` inside any of ``boxes (K, 2, 3)``."""
    inside = jnp.zeros(x.shape, bool)
    for k in range(boxes.shape[0]):
        lo, hi = boxes[k]
        inside |= (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]) & (z >= lo[2]) & (z <= hi[2])
    return inside


def _near_boxes(grids: KernelGrids, poses, widths, points):
    """``(B, N)`` bool: world ``points (N, 3)`` inside one of the fixed grid's or a finger grid's near boxes
    (``near_boxes``) of the grippers at ``poses (B, 4, 4)``, ``widths (B,)``. Outside every box a point is
    at least the grids' band (>= any allowed margin) from the gripper, so only these pairs can hit. Written
    per coordinate, so that it compiles to one fused elementwise pass."""
    d = [points[None, :, j] - poses[:, None, j, 3] for j in range(3)]
    x, y, z = (sum(d[j] * poses[:, None, j, i] for j in range(3)) for i in range(3))  # grasp frame
    offset = finger_offset(jnp, grids.sdf, widths, jnp.float32)
    ox, oy, oz = (offset[:, None, i] for i in range(3))
    return (_in_boxes(grids.fixed_boxes, x, y, z) | _in_boxes(grids.finger_boxes, x - ox, y - oy, z - oz)
            | _in_boxes(grids.finger_boxes, -x - ox, y - oy, z - oz))


def _grid_bounds(grid: SDFGrid, bounds, q):
    """``(M, 2)`` lower and upper bound of ``grid``'s lookup at grid-frame points ``q (M, 3)``; 1 m (farther
    than any margin) outside the grid's box, where the lookup is at least the band."""
    lo, hi = grid_box(jnp, grid, jnp.float32)
    inside = jnp.all((q >= lo) & (q <= hi), axis=-1)
    upper = jnp.asarray(grid.values.shape, jnp.int32) - 2
    cell = jnp.clip(jnp.floor((q - lo) / grid.voxel_size).astype(jnp.int32), 0, upper) // COARSE
    return jnp.where(inside[:, None], bounds[cell[:, 0], cell[:, 1], cell[:, 2]].astype(jnp.float32), 1.0)


def _bounds(grids: KernelGrids, q, offset):
    """``(M,)`` lower and ``(M,)`` upper bound of the gripper's signed distance at grasp-frame points ``q (M, 3)``
    with finger offsets ``offset (M, 3)`` (the distance is the least over the three grids, so are its bounds)."""
    sdf = grids.sdf
    mirrored = q * jnp.asarray([-1.0, 1.0, 1.0], q.dtype)
    b = jnp.minimum(_grid_bounds(sdf.fixed, grids.fixed_bounds, q),
                    jnp.minimum(_grid_bounds(sdf.finger, grids.finger_bounds, q - offset),
                                _grid_bounds(sdf.finger, grids.finger_bounds, mirrored - offset)))
    return b[:, 0], b[:, 1]


def _walk(flags, chunk: int, visit, state):
    """Visit the True entries of ``flags (M,)`` in order, ``chunk`` per loop step:
    ``state = visit(state, index (chunk,) int32, live (chunk,) bool)`` (the slots past the last are not live,
    their index clipped into range). As many steps as ``ceil(count / chunk)``."""
    rank = jnp.cumsum(flags, dtype=jnp.int32)  # the k-th True entry is where rank first reaches k
    total, slots = rank[-1], jnp.arange(chunk, dtype=jnp.int32)

    def step(s):
        first, state = s
        index = jnp.minimum(jnp.searchsorted(rank, first + slots + 1, method="scan"), rank.size - 1)
        return first + chunk, visit(state, index.astype(jnp.int32), first + slots < total)

    return jax.lax.while_loop(lambda s: s[0] < total, step, (jnp.int32(0), state))[1]


def _walk_near(grids: KernelGrids, P, W, points, near, margin, exact, state, hits_settle: bool = False):
    """Walk the pairs of ``near (B, N)`` (grasps ``P (B,4,4)``, ``W (B,)`` x ``points (N, 3)``), bound each
    one's distance, and hand those whose lower bound is below ``margin`` to
    ``state = exact(state, g, n, q, live)`` (grasp and point indices, ``q`` the point in the grasp frame,
    ``live`` the slots in use). With ``hits_settle`` (``state``: the ``(B,)`` bool hits) a pair whose upper
    bound is below ``margin`` marks its grasp hit without a lookup, and a grasp hit gets no more lookups."""
    B, N = near.shape
    chunk = max(1, B * N // _CHUNK_FRACTION)
    offset = finger_offset(jnp, grids.sdf, W, jnp.float32)

    def visit(state, pair, live):
        g, n = jnp.divmod(pair, N)
        q = _to_grasp(P[g], points[n])
        lo, hi = _bounds(grids, q, offset[g])
        undecided = live & (lo < margin)
        if hits_settle:
            state = state.at[g].max(live & (hi < margin))
            undecided &= ~state[g]
        return _walk(undecided, max(1, chunk // _EXACT_FRACTION),
                     lambda s, i, ok: exact(s, g[i], n[i], q[i], ok), state)

    return _walk(near.ravel(), chunk, visit, state)


def _near(grids: KernelGrids, P, W, valid, points, point_valid):
    return _near_boxes(grids, P, W, points) & valid[:, None] & point_valid


def _mask_block(grids: KernelGrids, P, W, valid, points, point_valid, margin):
    """``(B,)`` bool hits of one block of grasps (``valid (B,)``) against every valid point."""

    def exact(hit, g, n, q, live):
        return hit.at[g].max(live & (gripper_distance(jnp, grids.sdf, q[:, None], W[g], jnp.float32)[:, 0] < margin))

    near = _near(grids, P, W, valid, points, point_valid)
    return _walk_near(grids, P, W, points, near, margin, exact, jnp.zeros(P.shape[0], bool), hits_settle=True)


def _mask_of(grids: KernelGrids, poses, widths, points, point_valid, margin, todo):
    """``(G,)`` bool hits of the grasps flagged in ``todo (G,)`` (the others False), in blocks of those grasps
    alone: as many blocks as they fill."""
    G, N = poses.shape[0], points.shape[0]
    block = _block_size(G, N)
    count = jnp.sum(todo, dtype=jnp.int32)
    order = jnp.argsort(~todo, stable=True).astype(jnp.int32)  # the todo grasps first
    order = jnp.concatenate([order, jnp.zeros((-G) % block, jnp.int32)])
    slots = jnp.arange(block, dtype=jnp.int32)

    def step(s):
        k, hit = s
        rows = jax.lax.dynamic_slice(order, (k * block,), (block,))
        live = k * block + slots < count
        found = _mask_block(grids, poses[rows], widths[rows], live, points, point_valid, margin)
        return k + 1, hit.at[rows].max(found & live)

    return jax.lax.while_loop(lambda s: s[0] * block < count, step, (jnp.int32(0), jnp.zeros(G, bool)))[1]


@jax.jit
def collision_mask(grids: KernelGrids, poses, widths, points, margin=0.0, grasp_valid=None, point_valid=None):
    """``(G,)`` bool: True where a valid point lies inside the gripper or closer than ``margin`` (metres,
    at most ``sdf.band``).

    grids: ``prepare(GripperModel.sdf())``; poses: ``(G, 4, 4)`` ``T_world_grasp``; widths: ``(G,)``
    openings in metres; points: ``(N, 3)`` world frame, metres; grasp_valid ``(G,)`` / point_valid ``(N,)``:
    optional masks (invalid grasps are reported free, invalid points ignored). One compiled kernel per input
    shape, whatever the scene; its time follows the pairs near the grippers and stops early for grasps hit
    (see the module's note).
    """
    grasp_valid, point_valid = _defaults(poses, points, grasp_valid, point_valid)
    hit = jnp.zeros(poses.shape[0], bool)
    if points.shape[0] >= _EARLY_MIN_POINTS:  # every 8th point settles most colliding grasps
        hit = _mask_of(grids, poses, widths, points[::EARLY_STRIDE], point_valid[::EARLY_STRIDE], margin,
                       grasp_valid)
    return hit | _mask_of(grids, poses, widths, points, point_valid, margin, grasp_valid & ~hit)


def _depth_squared(margin, d):
    depth = jnp.maximum(margin - d, 0.0)
    return depth * depth


def _cost_block(grids: KernelGrids, P, W, valid, points, point_valid, margin):
    """``(B,)`` cost of one block of grasps."""

    def exact(total, g, n, q, live):
        d = gripper_distance(jnp, grids.sdf, q[:, None], W[g], jnp.float32)[:, 0]
        return total.at[g].add(jnp.where(live, _depth_squared(margin, d), 0.0))

    near = _near(grids, P, W, valid, points, point_valid)
    return _walk_near(grids, P, W, points, near, margin, exact, jnp.zeros(P.shape[0], jnp.float32))


def _pair_cost(grids: KernelGrids, margin, P, W, X):
    """``(M,)`` the cost of pair m: grasp ``P[m] (4,4)``, ``W[m]`` against world point ``X[m] (3,)``."""
    return _depth_squared(margin, _pair_distances(grids.sdf, P, W, X))


def _cost_and_gradients_block(grids: KernelGrids, P, W, valid, points, point_valid, margin):
    """One block's cost ``(B,)`` and its gradients in the block's poses ``(B,4,4)`` and widths ``(B,)`` (each
    grasp's cost depends on its own pose and width alone), in one walk."""

    def exact(out, g, n, q, live):
        value, pull = jax.vjp(lambda Pg, Wg: _pair_cost(grids, margin, Pg, Wg, points[n]), P[g], W[g])
        dP, dW = pull(live.astype(jnp.float32))
        return out[0].at[g].add(jnp.where(live, value, 0.0)), out[1].at[g].add(dP), out[2].at[g].add(dW)

    near = _near(grids, P, W, valid, points, point_valid)
    return _walk_near(grids, P, W, points, near, margin, exact, (jnp.zeros_like(W), jnp.zeros_like(P),
                                                                 jnp.zeros_like(W)))


def _points_cotangent_block(grids: KernelGrids, P, W, valid, points, point_valid, margin, ct):
    """``(N, 3)``: the points' cotangent from one block of grasps with cost cotangent ``ct (B,)``."""

    def exact(d_points, g, n, q, live):
        _, pull = jax.vjp(lambda X: _pair_cost(grids, margin, P[g], W[g], X), points[n])
        return d_points.at[n].add(pull(jnp.where(live, ct[g], 0.0))[0])

    near = _near(grids, P, W, valid, points, point_valid)
    return _walk_near(grids, P, W, points, near, margin, exact, jnp.zeros_like(points))


def _cost_and_gradients(grids, poses, widths, points, margin, grasp_valid, point_valid):
    return _per_grasp_blocks(lambda P, W, v: _cost_and_gradients_block(grids, P, W, v, points, point_valid, margin),
                             poses, widths, points.shape[0], grasp_valid)


@jax.custom_vjp
def _cost(grids, poses, widths, points, margin, grasp_valid, point_valid):
    return _per_grasp_blocks(lambda P, W, v: _cost_block(grids, P, W, v, points, point_valid, margin),
                             poses, widths, points.shape[0], grasp_valid)


def _cost_fwd(*primals):
    """The cost with its pose and width gradients (one walk); the points' cotangent, which needs the
    output's cotangent, only when the points are differentiated (a second walk in ``_cost_bwd``)."""
    args = tuple(jax.tree_util.tree_map(lambda p: p.value, a) for a in primals)
    cost, d_poses, d_widths = _cost_and_gradients(*args)
    return cost, (d_poses, d_widths, args if primals[3].perturbed else None)


def _cost_bwd(residuals, ct):
    d_poses, d_widths, args = residuals
    if isinstance(ct, jax.custom_derivatives.SymbolicZero):
        return (None,) * 7
    d_points = None
    if args is not None:
        grids, poses, widths, points, margin, grasp_valid, point_valid = args

        def block(total, b):
            return total + _points_cotangent_block(grids, *b[:3], points, point_valid, margin, b[3]), None

        blocks = _blocks(poses, widths, points.shape[0], grasp_valid, ct)
        d_points = jax.lax.scan(block, jnp.zeros_like(points), blocks)[0]
    return None, ct[:, None, None] * d_poses, ct * d_widths, d_points, None, None, None


_cost.defvjp(_cost_fwd, _cost_bwd, symbolic_zeros=True)


@jax.jit
def penetration_cost(grids: KernelGrids, poses, widths, points, margin=0.0, grasp_valid=None, point_valid=None):
    """``(G,)`` smooth cost, sum over valid points of ``max(margin - distance, 0)^2`` (m^2).

    Zero when every point is at least ``margin`` outside the gripper, growing with penetration depth;
    differentiable (reverse mode, first order) with respect to ``poses``, ``widths`` and ``points``.
    Arguments as ``collision_mask``.
    """
    grasp_valid, point_valid = _defaults(poses, points, grasp_valid, point_valid)
    return jnp.where(grasp_valid, _cost(grids, poses, widths, points, margin, grasp_valid, point_valid), 0.0)


def nearest_points(sdf: GripperSDF, poses, widths, points, k: int, point_valid=None):
    """Per grasp, the ``k`` valid ``points (N, 3)`` nearest its gripper (smallest signed distance): ``(G, k, 3)``
    world points and ``(G, k)`` bool (False where fewer than ``k`` points are valid). ``k <= N`` (static)."""
    _, point_valid = _defaults(poses, points, None, point_valid)

    def block(P, W):
        d = jnp.where(point_valid, _distances(sdf, P, W, points), jnp.inf)
        nearest, index = jax.lax.top_k(-d, k)
        return index, jnp.isfinite(nearest)

    index, valid = _per_grasp_blocks(block, poses, widths, points.shape[0])
    return points[index], valid


def penetration_cost_own_points(sdf: GripperSDF, poses, widths, points, margin=0.0, point_valid=None):
    """``(G,)`` ``penetration_cost`` of each grasp against its own ``points (G, K, 3)`` / ``point_valid (G, K)``
    (e.g. ``nearest_points``); unblocked: keep G x K small."""
    depth = jnp.maximum(margin - _distances(sdf, poses, widths, points), 0.0)
    valid = jnp.ones(points.shape[:2], bool) if point_valid is None else point_valid
    return jnp.sum(jnp.where(valid, depth * depth, 0.0), axis=-1)
