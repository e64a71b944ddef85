"""JAX collision kernels: the source of truth. Pure, jit/vmap/grad compatible, static shapes.

Grasps are processed in blocks (``lax.map`` over blocks, broadcasting inside) so memory stays at about
``block x N`` per step; blocks are checkpointed so ``jax.grad`` does not keep G x N intermediates either.
Padded grasps and points are excluded through ``grasp_valid`` / ``point_valid``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..types import GripperSDF
from .sdf_grid import gripper_distance

# grasp x point pairs per block: about 100 MB of temporaries on a CPU, 6 GB on a GPU (which needs them to fill)
_BLOCK_ELEMENTS = {"cpu": 1 << 20}
_BLOCK_ELEMENTS_ACCELERATOR = 1 << 26


def _per_grasp_blocks(per_block, poses, widths, n_points: int):
    """``per_block(poses (B,4,4), widths (B,)) -> (B, ...)`` (an array or a tuple of arrays) over all G grasps
    in blocks; returns ``(G, ...)``."""
    G = poses.shape[0]
    pairs = _BLOCK_ELEMENTS.get(jax.default_backend(), _BLOCK_ELEMENTS_ACCELERATOR)
    block = max(1, min(G, pairs // max(n_points, 1)))
    pad = (-G) % block
    poses = jnp.concatenate([poses, jnp.broadcast_to(jnp.eye(4, dtype=poses.dtype), (pad, 4, 4))])
    widths = jnp.concatenate([widths, jnp.zeros(pad, widths.dtype)])
    out = jax.lax.map(jax.checkpoint(lambda a: per_block(*a)),
                      (poses.reshape(-1, block, 4, 4), widths.reshape(-1, block)))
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
def collision_mask(sdf: GripperSDF, poses, widths, points, margin=0.0, grasp_valid=None, point_valid=None):
    """``(G,)`` bool: True where a valid point lies inside the gripper or closer than ``margin`` (metres).

    sdf: the gripper's grids (``GripperModel.sdf()``); poses: ``(G, 4, 4)`` ``T_world_grasp``; widths:
    ``(G,)`` openings in metres; points: ``(N, 3)`` world frame, metres; grasp_valid ``(G,)`` /
    point_valid ``(N,)``: optional masks (invalid grasps are reported free, invalid points ignored).
    """
    grasp_valid, point_valid = _defaults(poses, points, grasp_valid, point_valid)

    def block(P, W):
        return jnp.any((_distances(sdf, P, W, points) < margin) & point_valid, axis=-1)

    return _per_grasp_blocks(block, poses, widths, points.shape[0]) & grasp_valid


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
