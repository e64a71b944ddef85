"""JAX collision kernels: the source of truth. Pure, jit/vmap/grad compatible, static shapes.

Grasps are processed in blocks (``lax.map`` over blocks, broadcasting inside) so memory stays at about
``block x N`` per step; blocks are checkpointed so ``jax.grad`` does not keep G x N intermediates either.
Padded grasps and points are excluded through ``grasp_valid`` / ``point_valid``.

``collision_mask`` keeps the pairs whose point lies in one of the gripper's grid boxes, the only ones that
can hit, and evaluates the distance for those alone; ``penetration_cost`` evaluates every pair.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..types import GripperSDF, SDFGrid
from .sdf_grid import finger_offset, grid_box, gripper_distance

# grasp x point pairs per block: about 100 MB of temporaries on a CPU, 6 GB on a GPU (which needs them to fill)
_BLOCK_ELEMENTS = {"cpu": 1 << 20}
_BLOCK_ELEMENTS_ACCELERATOR = 1 << 26
_CHUNK_FRACTION = 64  # collision_mask evaluates up to block x N / 64 candidate pairs per loop step


def grasps_per_block(n_points: int) -> int:
    """How many grasps one block holds against ``n_points`` points on JAX's default backend (>= 1)."""
    pairs = _BLOCK_ELEMENTS.get(jax.default_backend(), _BLOCK_ELEMENTS_ACCELERATOR)
    return max(1, pairs // max(n_points, 1))


def _block_size(n_grasps: int, n_points: int) -> int:
    return max(1, min(n_grasps, grasps_per_block(n_points)))


def _per_grasp_blocks(per_block, poses, widths, n_points: int, *per_grasp):
    """``per_block(poses (B,4,4), widths (B,), *per_grasp (B,)) -> (B, ...)`` (an array or a tuple of arrays)
    over all G grasps in blocks; returns ``(G, ...)``. Padding grasps (identity, width 0) fill the last block."""
    G = poses.shape[0]
    block = _block_size(G, n_points)
    pad = (-G) % block
    poses = jnp.concatenate([poses, jnp.broadcast_to(jnp.eye(4, dtype=poses.dtype), (pad, 4, 4))])
    rows = [jnp.concatenate([a, jnp.zeros(pad, a.dtype)]) for a in (widths, *per_grasp)]
    out = jax.lax.map(jax.checkpoint(lambda a: per_block(*a)),
                      (poses.reshape(-1, block, 4, 4), *(a.reshape(-1, block) for a in rows)))
    return jax.tree_util.tree_map(lambda x: x.reshape(-1, *x.shape[2:])[:G], out)


def _distances(sdf: GripperSDF, poses, widths, points):
    """Signed distances ``(B, N)`` of world ``points`` (``(N, 3)`` shared, or ``(B, N, 3)`` one set per
    gripper) to grippers at ``poses (B, 4, 4)``."""
    points = points[None] if points.ndim == 2 else points
    p_grasp = jnp.einsum("bnj,bji->bni", points - poses[:, None, :3, 3], poses[:, :3, :3], precision="highest")
    return gripper_distance(jnp, sdf, p_grasp, widths, jnp.float32)


def _defaults(poses, points, grasp_valid, point_valid):
    G, N = poses.shape[0], points.shape[0]
    grasp_valid = jnp.ones(G, bool) if grasp_valid is None else jnp.asarray(grasp_valid, bool)
    point_valid = jnp.ones(N, bool) if point_valid is None else jnp.asarray(point_valid, bool)
    return grasp_valid, point_valid


@jax.jit
def penetration_cost(sdf: GripperSDF, poses, widths, points, margin=0.0, grasp_valid=None, point_valid=None):
    """``(G,)`` smooth cost, sum over valid points of ``max(margin - distance, 0)^2`` (m^2).

    Zero when every point is at least ``margin`` outside the gripper, growing with penetration depth;
    differentiable with respect to ``poses``, ``widths`` and ``points``. Arguments as ``collision_mask``.
    """
    grasp_valid, point_valid = _defaults(poses, points, grasp_valid, point_valid)

    def block(P, W):
        depth = jnp.maximum(margin - _distances(sdf, P, W, points), 0.0)
        return jnp.sum(jnp.where(point_valid, depth * depth, 0.0), axis=-1)

    return jnp.where(grasp_valid, _per_grasp_blocks(block, poses, widths, points.shape[0]), 0.0)


def _in_box(grid: SDFGrid, x, y, z):
    """Bool, the shape of ``x``: grid-frame points ``(x, y, z)`` inside the grid's box."""
    lo, hi = grid_box(jnp, grid, jnp.float32)
    return (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]) & (z >= lo[2]) & (z <= hi[2])


def _near_boxes(sdf: GripperSDF, poses, widths, points):
    """``(B, N)`` bool: world ``points (N, 3)`` inside the fixed grid's box or a finger grid's box of the
    grippers at ``poses (B, 4, 4)``, ``widths (B,)``. Outside every box a point is at least the grids'
    band (>= any allowed margin) from the gripper, so only these pairs can hit. Written per coordinate,
    so that it compiles to one fused elementwise pass."""
    d = [points[None, :, j] - poses[:, None, j, 3] for j in range(3)]
    x, y, z = (sum(d[j] * poses[:, None, j, i] for j in range(3)) for i in range(3))  # grasp frame
    offset = finger_offset(jnp, sdf, widths, jnp.float32)
    ox, oy, oz = (offset[:, None, i] for i in range(3))
    return (_in_box(sdf.fixed, x, y, z) | _in_box(sdf.finger, x - ox, y - oy, z - oz)
            | _in_box(sdf.finger, -x - ox, y - oy, z - oz))


@jax.jit
def collision_mask(sdf: GripperSDF, poses, widths, points, margin=0.0, grasp_valid=None, point_valid=None):
    """``(G,)`` bool: True where a valid point lies inside the gripper or closer than ``margin`` (metres,
    at most ``sdf.band``).

    sdf: the gripper's grids (``GripperModel.sdf()``); poses: ``(G, 4, 4)`` ``T_world_grasp``; widths:
    ``(G,)`` openings in metres; points: ``(N, 3)`` world frame, metres; grasp_valid ``(G,)`` /
    point_valid ``(N,)``: optional masks (invalid grasps are reported free, invalid points ignored).

    Only a pair whose point lies in one of the gripper's grid boxes can hit (``_near_boxes``). Per grasp
    block their running count locates them, and the distance is evaluated for them alone, a fixed number
    per loop step and as many steps as the block has such pairs: one compiled kernel per input shape,
    whatever the scene.
    """
    grasp_valid, point_valid = _defaults(poses, points, grasp_valid, point_valid)
    N = points.shape[0]
    chunk = max(1, _block_size(poses.shape[0], N) * N // _CHUNK_FRACTION)
    slots = jnp.arange(chunk, dtype=jnp.int32)

    def block(P, W, valid):
        near = _near_boxes(sdf, P, W, points) & valid[:, None] & point_valid
        rank = jnp.cumsum(near.ravel(), dtype=jnp.int32)  # the k-th candidate is where rank first reaches k
        end = rank.reshape(near.shape)[:, -1]  # grasp b's candidates: end[b-1] .. end[b]
        start = jnp.concatenate([jnp.zeros(1, jnp.int32), end[:-1]])

        def step(state):  # the candidates first .. first + chunk, in grasp order
            first, hit = state
            pair = jnp.searchsorted(rank, first + slots + 1, method="scan")
            g, n = jnp.divmod(jnp.minimum(pair, rank.size - 1), N)
            d = _distances(sdf, P[g], W[g], points[n][:, None, :])[:, 0]
            run = jnp.cumsum((d < margin) & (first + slots < rank[-1]), dtype=jnp.int32)
            run = jnp.concatenate([jnp.zeros(1, jnp.int32), run])
            lo, hi = (jnp.clip(a - first, 0, chunk) for a in (start, end))
            return first + chunk, hit | (run[hi] > run[lo])

        return jax.lax.while_loop(lambda s: s[0] < rank[-1], step, (jnp.int32(0), jnp.zeros(P.shape[0], bool)))[1]

    return _per_grasp_blocks(block, poses, widths, N, grasp_valid)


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
