"""NVIDIA Warp collision kernels (CUDA and CPU): culled, early-exit versions of the JAX kernels.
(The check on CUDA uses the tiled kernel of ``_collision_warp_tiles``; this module's ``collide`` on the CPU.)

Thread layout: one thread per (grasp g, covering sphere s), ``tid = g * S + s`` with
``S = S_fixed + 2 * S_finger`` (the fixed spheres, nearest the grasp centre first, then the +x
finger's and the mirrored -x finger's).
A thread visits only the scene points inside its sphere (inflated by the margin), walking the buckets of
a ``SceneBuckets`` grid built once per cloud, so the cost follows the points near each gripper, not all
points.
``collide`` stops as soon as its grasp is known to collide (its own hit, or another thread's).
``penetration`` counts each point once per grasp: in the first sphere that contains it.
No G x N array is ever made: extra memory is O(G + N + grid size). ``_collision_warp_gripper.WarpGripper``
holds a gripper on a device and launches these.
"""

from __future__ import annotations

import functools

import numpy as np
import warp as wp

from ..types import GripperSDF


@wp.func
def grid_value(values: wp.array3d(dtype=wp.float16), origin: wp.vec3, h: float, p: wp.vec3) -> float:
    """Trilinear lookup, defined outside the box as (value at the nearest box point) + distance to it."""
    u = (p - origin) / h
    ux = wp.clamp(u[0], 0.0, float(values.shape[0] - 1))
    uy = wp.clamp(u[1], 0.0, float(values.shape[1] - 1))
    uz = wp.clamp(u[2], 0.0, float(values.shape[2] - 1))
    outside = wp.length(wp.vec3(u[0] - ux, u[1] - uy, u[2] - uz)) * h
    ix = wp.min(int(ux), values.shape[0] - 2)
    iy = wp.min(int(uy), values.shape[1] - 2)
    iz = wp.min(int(uz), values.shape[2] - 2)
    fx = ux - float(ix)
    fy = uy - float(iy)
    fz = uz - float(iz)
    c00 = float(values[ix, iy, iz]) * (1.0 - fz) + float(values[ix, iy, iz + 1]) * fz
    c01 = float(values[ix, iy + 1, iz]) * (1.0 - fz) + float(values[ix, iy + 1, iz + 1]) * fz
    c10 = float(values[ix + 1, iy, iz]) * (1.0 - fz) + float(values[ix + 1, iy, iz + 1]) * fz
    c11 = float(values[ix + 1, iy + 1, iz]) * (1.0 - fz) + float(values[ix + 1, iy + 1, iz + 1]) * fz
    c0 = c00 * (1.0 - fy) + c01 * fy
    c1 = c10 * (1.0 - fy) + c11 * fy
    return c0 * (1.0 - fx) + c1 * fx + outside


@wp.func
def finger_origin(table: wp.array(dtype=wp.vec3), max_width: float, width: float) -> wp.vec3:
    last = table.shape[0] - 1
    t = wp.clamp(width / max_width, 0.0, 1.0) * float(last)
    i = wp.min(int(t), last - 1)
    f = t - float(i)
    return table[i] * (1.0 - f) + table[i + 1] * f


@wp.func
def sphere_in_grasp(spheres: wp.array(dtype=wp.vec4), n_fixed: int, n_finger: int, s: int,
                    offset: wp.vec3) -> wp.vec4:
    """Sphere ``s`` (centre in the grasp frame, radius) at the current finger offset: the fixed ones
    first, then the +x finger's, then the -x finger's (mirrored)."""
    if s < n_fixed:
        return spheres[s]
    j = s - n_fixed
    side = j / n_finger
    sp = spheres[n_fixed + j - side * n_finger]
    c = wp.vec3(sp[0], sp[1], sp[2]) + offset
    if side == 1:
        c = wp.vec3(-c[0], c[1], c[2])
    return wp.vec4(c[0], c[1], c[2], sp[3])


@wp.func
def to_grasp(T: wp.mat44, p: wp.vec3) -> wp.vec3:
    """World point -> grasp frame: R^T (p - t) for ``T = T_world_grasp``."""
    q = p - wp.vec3(T[0, 3], T[1, 3], T[2, 3])
    return wp.vec3(T[0, 0] * q[0] + T[1, 0] * q[1] + T[2, 0] * q[2],
                   T[0, 1] * q[0] + T[1, 1] * q[1] + T[2, 1] * q[2],
                   T[0, 2] * q[0] + T[1, 2] * q[1] + T[2, 2] * q[2])


@wp.func
def box_value(values: wp.array3d(dtype=wp.float16), origin: wp.vec3, h: float, p: wp.vec3) -> float:
    """``grid_value`` inside the grid box; outside it a stand-in of 1 m. Exact for any test against a
    margin <= band: outside the box the true lookup is at least band + one voxel."""
    u = (p - origin) / h
    if u[0] < 0.0 or u[1] < 0.0 or u[2] < 0.0:
        return 1.0
    if u[0] > float(values.shape[0] - 1) or u[1] > float(values.shape[1] - 1) or u[2] > float(values.shape[2] - 1):
        return 1.0
    return grid_value(values, origin, h, p)


@wp.func
def gripper_distance(fixed: wp.array3d(dtype=wp.float16), fixed_origin: wp.vec3, fixed_h: float,
                     finger: wp.array3d(dtype=wp.float16), finger_grid_origin: wp.vec3, finger_h: float,
                     offset: wp.vec3, p: wp.vec3) -> float:
    """Gripper signed distance at grasp-frame point ``p``, clipped to 1 m outside the grid boxes."""
    d = box_value(fixed, fixed_origin, fixed_h, p)
    d = wp.min(d, box_value(finger, finger_grid_origin, finger_h, p - offset))
    return wp.min(d, box_value(finger, finger_grid_origin, finger_h, wp.vec3(-p[0], p[1], p[2]) - offset))


@wp.kernel
def bucket_keys(
    points: wp.array(dtype=wp.vec3),            # (N,) world, metres
    origin: wp.vec3,                            # corner of the bucket grid
    cell: float,                                # bucket side, metres
    nx: int,
    ny: int,
    nz: int,
    keys: wp.array(dtype=wp.int32),             # (2N,) out: flat cell index (radix sort needs 2N)
    ids: wp.array(dtype=wp.int32),              # (2N,) out: point index
):
    i = wp.tid()
    u = (points[i] - origin) / cell
    cx = wp.clamp(int(wp.floor(u[0])), 0, nx - 1)
    cy = wp.clamp(int(wp.floor(u[1])), 0, ny - 1)
    cz = wp.clamp(int(wp.floor(u[2])), 0, nz - 1)
    keys[i] = (cx * ny + cy) * nz + cz
    ids[i] = i


@wp.kernel
def bucket_ranges(
    keys: wp.array(dtype=wp.int32),             # (2N,) sorted flat cell index (first N used)
    ids: wp.array(dtype=wp.int32),              # (2N,) point index in key order
    points: wp.array(dtype=wp.vec3),            # (N,)
    n: int,
    sorted_points: wp.array(dtype=wp.vec3),     # (N,) out: points in cell order
    cell_start: wp.array(dtype=wp.int32),       # (cells,) out, pre-zeroed: first sorted index of each cell
    cell_end: wp.array(dtype=wp.int32),         # (cells,) out, pre-zeroed: one past the last
):
    k = wp.tid()
    c = keys[k]
    sorted_points[k] = points[ids[k]]
    if k == 0 or keys[k - 1] != c:
        cell_start[c] = k
    if k == n - 1 or keys[k + 1] != c:
        cell_end[c] = k + 1


@wp.struct
class Scene:
    """Scene points sorted into buckets (see ``SceneBuckets``)."""

    points: wp.array(dtype=wp.vec3)             # (N,) world, metres, in bucket order
    start: wp.array(dtype=wp.int32)             # (nx * ny * nz,) first index into points of each bucket
    end: wp.array(dtype=wp.int32)               # (nx * ny * nz,) one past the last
    origin: wp.vec3                             # corner of the bucket grid, metres
    cell: float                                 # bucket side, metres
    nx: int
    ny: int
    nz: int


@wp.struct
class Gripper:
    """A gripper's grids, finger-offset table and covering spheres (see ``WarpGripper``)."""

    fixed: wp.array3d(dtype=wp.float16)         # grasp frame
    fixed_origin: wp.vec3
    fixed_h: float
    finger: wp.array3d(dtype=wp.float16)        # finger frame
    finger_origin: wp.vec3
    finger_h: float
    table: wp.array(dtype=wp.vec3)              # (K,) finger offsets over [0, max_width]
    max_width: float
    spheres: wp.array(dtype=wp.vec4)            # (S_fixed + S_finger,) grasp / finger frame
    n_fixed: int
    n_finger: int


@wp.func
def walk_sphere(grip: Gripper, T: wp.mat44, s: int, offset: wp.vec3, margin: float) -> wp.vec4:
    """Sphere ``s`` in the world frame, radius inflated by ``margin``."""
    sp = sphere_in_grasp(grip.spheres, grip.n_fixed, grip.n_finger, s, offset)
    c = wp.transform_point(T, wp.vec3(sp[0], sp[1], sp[2]))
    return wp.vec4(c[0], c[1], c[2], sp[3] + margin)


@wp.func
def cell_range(scene: Scene, sphere: wp.vec4, axis: int, n: int) -> wp.vec2i:
    """First and last bucket index along ``axis`` touched by the sphere (last < first when none)."""
    lo = int(wp.floor((sphere[axis] - sphere[3] - scene.origin[axis]) / scene.cell))
    hi = int(wp.floor((sphere[axis] + sphere[3] - scene.origin[axis]) / scene.cell))
    return wp.vec2i(wp.max(lo, 0), wp.min(hi, n - 1))


@wp.func
def bucket_points(scene: Scene, sphere: wp.vec4, cx: int, cy: int, cz: int) -> wp.vec2i:
    """``[start, end)`` of bucket (cx, cy, cz) in ``scene.points``; empty when the sphere misses it."""
    lo = scene.origin + wp.vec3(float(cx), float(cy), float(cz)) * scene.cell
    c = wp.vec3(sphere[0], sphere[1], sphere[2])
    q = wp.vec3(wp.clamp(c[0], lo[0], lo[0] + scene.cell), wp.clamp(c[1], lo[1], lo[1] + scene.cell),
                wp.clamp(c[2], lo[2], lo[2] + scene.cell))
    if wp.length_sq(q - c) > sphere[3] * sphere[3]:
        return wp.vec2i(0, 0)
    b = (cx * scene.ny + cy) * scene.nz + cz
    return wp.vec2i(scene.start[b], scene.end[b])


@wp.func
def distance(grip: Gripper, offset: wp.vec3, q: wp.vec3) -> float:
    return gripper_distance(grip.fixed, grip.fixed_origin, grip.fixed_h, grip.finger, grip.finger_origin,
                            grip.finger_h, offset, q)


@wp.func
def inside(sphere: wp.vec4, p: wp.vec3) -> bool:
    return wp.length_sq(p - wp.vec3(sphere[0], sphere[1], sphere[2])) <= sphere[3] * sphere[3]


@wp.kernel
def collide(
    # inputs
    poses: wp.array(dtype=wp.mat44),            # (G,) T_world_grasp
    widths: wp.array(dtype=float),              # (G,) metres
    scene: Scene,
    grip: Gripper,
    margin: float,
    # outputs (pre-zeroed)
    hit: wp.array(dtype=wp.int32),              # (G,) 1 = collides
):
    tid = wp.tid()
    n_spheres = grip.n_fixed + 2 * grip.n_finger
    g = tid / n_spheres
    if hit[g] != 0:
        return
    T = poses[g]
    offset = finger_origin(grip.table, grip.max_width, widths[g])
    sphere = walk_sphere(grip, T, tid - g * n_spheres, offset, margin)
    rx, ry, rz = cell_range(scene, sphere, 0, scene.nx), cell_range(scene, sphere, 1, scene.ny), \
        cell_range(scene, sphere, 2, scene.nz)
    for cx in range(rx[0], rx[1] + 1):
        for cy in range(ry[0], ry[1] + 1):
            for cz in range(rz[0], rz[1] + 1):
                span = bucket_points(scene, sphere, cx, cy, cz)
                for k in range(span[0], span[1]):
                    if hit[g] != 0:  # another sphere of this grasp (running alongside on a GPU) found a hit
                        return
                    p = scene.points[k]
                    if inside(sphere, p) and distance(grip, offset, to_grasp(T, p)) < margin:
                        hit[g] = 1
                        return


@wp.kernel
def penetration(
    # inputs: as collide
    poses: wp.array(dtype=wp.mat44),
    widths: wp.array(dtype=float),
    scene: Scene,
    grip: Gripper,
    margin: float,
    # outputs (pre-zeroed)
    cost: wp.array(dtype=float),                # (G,) sum of max(margin - d, 0)^2, m^2
):
    tid = wp.tid()
    n_spheres = grip.n_fixed + 2 * grip.n_finger
    g = tid / n_spheres
    s = tid - g * n_spheres
    T = poses[g]
    offset = finger_origin(grip.table, grip.max_width, widths[g])
    sphere = walk_sphere(grip, T, s, offset, margin)
    rx, ry, rz = cell_range(scene, sphere, 0, scene.nx), cell_range(scene, sphere, 1, scene.ny), \
        cell_range(scene, sphere, 2, scene.nz)
    total = float(0.0)  # noqa: UP018 (Warp: a dynamic variable, not a constant)
    for cx in range(rx[0], rx[1] + 1):
        for cy in range(ry[0], ry[1] + 1):
            for cz in range(rz[0], rz[1] + 1):
                span = bucket_points(scene, sphere, cx, cy, cz)
                for k in range(span[0], span[1]):
                    p = scene.points[k]
                    if inside(sphere, p):
                        first = int(1)  # noqa: UP018
                        for e in range(s):  # counted by an earlier sphere already?
                            if inside(walk_sphere(grip, T, e, offset, margin), p):
                                first = 0
                                break
                        if first == 1:
                            depth = wp.max(margin - distance(grip, offset, to_grasp(T, p)), 0.0)
                            total += depth * depth
    if total > 0.0:
        wp.atomic_add(cost, g, total)


POINT_BLOCKS = 64  # penetration_dense: points are split into this many blocks, one thread each per grasp


@wp.kernel
def penetration_dense(
    # inputs
    poses: wp.array(dtype=wp.mat44),
    widths: wp.array(dtype=float),
    points: wp.array(dtype=wp.vec3),
    point_valid: wp.array(dtype=wp.int32),      # (N,) 1 = use the point
    fixed: wp.array3d(dtype=wp.float16),
    finger: wp.array3d(dtype=wp.float16),
    grid_origins: wp.array(dtype=wp.vec3),      # (2,) fixed, finger (vectors travel as arrays through JAX)
    grid_voxels: wp.array(dtype=float),         # (2,) fixed, finger
    table: wp.array(dtype=wp.vec3),
    max_width: float,
    margin: float,
    # in-out (zeros on entry)
    cost: wp.array(dtype=float),                # (G,) sum of max(margin - d, 0)^2, m^2
):
    """Thread layout (g, b): grasp g sums point block b (every POINT_BLOCKS-th point from b) and adds it
    once. No buckets, so it runs inside ``jax.jit`` through ``wp.jax_kernel``, where every argument must be
    an array or a static scalar."""
    g, b = wp.tid()
    T = poses[g]
    offset = finger_origin(table, max_width, widths[g])
    total = float(0.0)  # noqa: UP018 (Warp: a dynamic variable, not a constant)
    for n in range(b, points.shape[0], POINT_BLOCKS):
        if point_valid[n] != 0:
            d = gripper_distance(fixed, grid_origins[0], grid_voxels[0], finger, grid_origins[1], grid_voxels[1],
                                 offset, to_grasp(T, points[n]))
            depth = wp.max(margin - d, 0.0)
            total += depth * depth
    if total > 0.0:
        wp.atomic_add(cost, g, total)


class SceneBuckets:
    """Scene points sorted into cubic buckets of a dense grid over their bounds (one build per cloud).

    Replaces ``wp.HashGrid``: the kernels walk only the buckets their sphere overlaps and read the points
    of a bucket contiguously. At most ``MAX_BUCKETS`` buckets; the side grows for very large scenes."""

    def __init__(self, points: wp.array, cell: float, bounds: tuple[np.ndarray, np.ndarray], device: str):
        lo, hi = (np.asarray(b, np.float64) for b in bounds)
        extent = np.maximum(hi - lo, 1e-6)
        cell = max(cell, float(np.cbrt(np.prod(extent) / MAX_BUCKETS)) * 1.01)
        self.dims = tuple(int(d) for d in np.maximum(np.ceil(extent / cell), 1))
        self.origin, self.cell, n = wp.vec3(*lo.astype(np.float32)), float(cell), len(points)
        keys = wp.empty(2 * n, dtype=wp.int32, device=device)
        ids = wp.empty(2 * n, dtype=wp.int32, device=device)
        wp.launch(bucket_keys, dim=n, device=device, inputs=[points, self.origin, self.cell, *self.dims],
                  outputs=[keys, ids])
        wp.utils.radix_sort_pairs(keys, ids, n)
        self.points = wp.empty(n, dtype=wp.vec3, device=device)
        cells = int(np.prod(self.dims))
        self.start = wp.zeros(cells, dtype=wp.int32, device=device)
        self.end = wp.zeros(cells, dtype=wp.int32, device=device)
        wp.launch(bucket_ranges, dim=n, device=device, inputs=[keys, ids, points, n],
                  outputs=[self.points, self.start, self.end])

    def struct(self) -> Scene:
        scene = Scene()
        scene.points, scene.start, scene.end = self.points, self.start, self.end
        scene.origin, scene.cell = self.origin, self.cell
        scene.nx, scene.ny, scene.nz = self.dims
        return scene


MAX_BUCKETS = 1 << 21


@functools.cache
def jax_kernel(kernel, *outputs: str):
    """``kernel`` as a JAX function (Warp's FFI) whose arguments named ``outputs`` are updated in place and
    returned."""
    return wp.jax_kernel(kernel, num_outputs=len(outputs), in_out_argnames=list(outputs))


def jax_penetration(sdf: GripperSDF, margin: float = 0.0):
    """A function of JAX float32 arrays ``(poses (G,4,4), widths (G,), points (N,3), point_valid (N,) bool)``
    returning ``(G,)`` float32 penetration costs (m^2, values only) from ``penetration_dense`` through Warp's
    JAX interop, so that it can sit inside ``jax.jit``; ``sdf`` and ``margin`` are baked in."""
    import jax.numpy as jnp

    fixed, finger = (jnp.asarray(g.values, jnp.float16) for g in (sdf.fixed, sdf.finger))
    origins = jnp.asarray(np.stack([sdf.fixed.origin, sdf.finger.origin]), jnp.float32)
    voxels = jnp.asarray([sdf.fixed.voxel_size, sdf.finger.voxel_size], jnp.float32)
    table = jnp.asarray(sdf.finger_offsets, jnp.float32)

    def cost(poses, widths, points, point_valid):
        (out,) = jax_kernel(penetration_dense, "cost")(
            poses, widths, points, point_valid.astype(jnp.int32), fixed, finger, origins, voxels, table,
            float(sdf.max_width), float(margin), jnp.zeros(poses.shape[0], jnp.float32),
            launch_dims=(poses.shape[0], POINT_BLOCKS))
        return out

    return cost
