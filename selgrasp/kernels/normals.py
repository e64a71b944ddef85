"""Surface normals by principal component analysis of k nearest neighbours (as Open3D's ``estimate_normals``
with ``KDTreeSearchParamKNN``, within 2 degrees in the tests), oriented towards a viewpoint, and exact normals at an
object's occluding contour from its mask; jit-compiled."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from .neighbors import knn


@functools.partial(jax.jit, static_argnames=("k",))
def estimate_normals(points, valid, k: int = 20, viewpoint=(0.0, 0.0, 0.0)):
    """Unit normals ``(N, 3)``: the smallest-eigenvalue direction of each point's neighbourhood covariance,
    flipped to face ``viewpoint`` (3,) (the camera origin for camera-frame clouds). points ``(N, 3)`` metres,
    valid ``(N,)`` bool; invalid points get (0, 0, 0)."""
    distance, index = knn(points, valid, k)
    used = jnp.isfinite(distance)[..., None]
    neighbours = points[index]
    count = jnp.maximum(used.sum(axis=1), 1)
    centre = jnp.sum(jnp.where(used, neighbours, 0.0), axis=1) / count
    offsets = jnp.where(used, neighbours - centre[:, None, :], 0.0)
    covariance = jnp.einsum("nki,nkj->nij", offsets, offsets, precision="highest") / count[..., None]
    _, vectors = jnp.linalg.eigh(covariance)
    normal = vectors[:, :, 0]
    toward = jnp.asarray(viewpoint, points.dtype) - points
    normal = jnp.where(jnp.sum(normal * toward, axis=-1, keepdims=True) < 0, -normal, normal)
    return jnp.where(valid[:, None], normal, 0.0)


SMOOTHING_PX = 2  # half-width of the box filter that smooths the mask before its gradient
EDGE_PX = 1.5  # a contour pixel has a pixel outside the mask this far along its outward normal
PROBE_PX = 4.0  # how far outside the contour the background depth is read, pixels
MIN_DEPTH_STEP = 0.01  # m: the background must be at least this much farther for an occluding contour


@jax.jit
def contour_normals(mask, depth, K):
    """Normals at the target's occluding contour, from the image alone.

    Where the mask's edge is an occluding contour (the pixel just outside is background: no depth, or at least
    MIN_DEPTH_STEP farther), the surface normal is perpendicular to the viewing ray and projects onto the
    contour's outward 2D normal; that fixes it exactly, where PCA of a one-sided neighbourhood tilts it towards
    the camera. Edges against a support or an occluder are not contours and are left out.

    mask: ``(H, W)`` bool; depth: ``(H, W)`` metres; K: ``(3, 3)``. Returns ``normals (H*W, 3)`` (camera frame,
    unit) and ``on_contour (H*W,)`` bool.
    """
    H, W = mask.shape
    m = mask.astype(jnp.float32)
    width = 2 * SMOOTHING_PX + 1
    kernel = jnp.ones((width,), jnp.float32) / width
    smooth = jax.vmap(lambda row: jnp.convolve(row, kernel, mode="same"))(m)
    smooth = jax.vmap(lambda col: jnp.convolve(col, kernel, mode="same"), in_axes=1, out_axes=1)(smooth)
    gy, gx = jnp.gradient(smooth)
    norm = jnp.hypot(gx, gy)
    nx, ny = -gx / jnp.maximum(norm, 1e-9), -gy / jnp.maximum(norm, 1e-9)  # outward
    v, u = jnp.meshgrid(jnp.arange(H, dtype=jnp.float32), jnp.arange(W, dtype=jnp.float32), indexing="ij")
    def look(distance):
        uo = jnp.clip(jnp.round(u + distance * nx), 0, W - 1).astype(jnp.int32)
        vo = jnp.clip(jnp.round(v + distance * ny), 0, H - 1).astype(jnp.int32)
        return vo, uo

    outside = depth[look(PROBE_PX)]
    background = (outside <= 0) | (outside > depth + MIN_DEPTH_STEP)
    on_contour = mask & (norm > 0.05) & ~mask[look(EDGE_PX)] & background & (depth > 0)
    # The tangent plane at a contour point contains the viewing ray, so it projects to the contour's tangent
    # line: with normalised image coordinates (x, y), the line is N_x x + N_y y + N_z = 0. Its pixel-space
    # normal (nx, ny) is proportional to (N_x / fx, N_y / fy), and N_z follows from N . (x, y, 1) = 0.
    x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    Nx, Ny = nx * K[0, 0], ny * K[1, 1]
    normal = jnp.stack([Nx, Ny, -(Nx * x + Ny * y)], axis=-1)
    normal = normal / jnp.maximum(jnp.linalg.norm(normal, axis=-1, keepdims=True), 1e-12)
    return normal.reshape(-1, 3), on_contour.reshape(-1)
