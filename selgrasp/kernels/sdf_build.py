"""Offline: collision meshes -> signed-distance grids, cached on disk; grids -> covering spheres.

Distances are exact (Open3D's ``RaycastingScene.compute_distance``, closest point on the triangles). The
inside test is a multi-ray parity vote per connected shell (five fixed directions, majority of odd
crossing counts), robust to the open seams and stray faces of real meshes. A union of shells is
``min`` over shells outside (exact) and ``-distance to the nearest surface`` inside (never deeper than
the truth). Grids are stored in float16 under the user cache directory, keyed by a hash of the geometry
and the settings, so they are rebuilt whenever either changes.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import threading
import uuid
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..cache import cache_dir
from ..types import GripperSDF, SDFGrid

if TYPE_CHECKING:
    import trimesh

log = logging.getLogger("selgrasp")

FORMAT_VERSION = 3  # 3: _far_grid's box a micrometre cube
_RAY_DIRECTIONS = np.array([[0.5377, 0.1834, 0.8229], [-0.3588, 0.8630, -0.3556], [0.7254, -0.5861, 0.3608],
                            [-0.6307, -0.7124, 0.3083], [0.1247, 0.2931, -0.9479]])
_RAY_DIRECTIONS /= np.linalg.norm(_RAY_DIRECTIONS, axis=1, keepdims=True)


def mesh_signed_distance(meshes: list[trimesh.Trimesh], points: np.ndarray) -> np.ndarray:
    """Signed distance (metres, negative inside) of ``points (N, 3)`` to the union of ``meshes``."""
    import open3d as o3d

    pts = o3d.core.Tensor(np.ascontiguousarray(points, dtype=np.float32))
    dist = np.full(len(points), np.inf)
    inside = np.zeros(len(points), dtype=bool)
    for mesh in meshes:
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, dtype=np.float32)),
                            o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)))
        dist = np.minimum(dist, scene.compute_distance(pts).numpy())
        lo, hi = mesh.bounds
        near = np.flatnonzero(np.all((points >= lo - 1e-6) & (points <= hi + 1e-6), axis=1))
        if len(near) == 0:
            continue
        origins = points[near].astype(np.float32)
        votes = np.zeros(len(near), dtype=np.int32)
        for d in _RAY_DIRECTIONS:
            rays = np.concatenate([origins, np.broadcast_to(d.astype(np.float32), origins.shape)], axis=1)
            votes += scene.count_intersections(o3d.core.Tensor(rays)).numpy() % 2
        inside[near] |= 2 * votes > len(_RAY_DIRECTIONS)
    return np.where(inside, -dist, dist)


def build_grid(meshes: list[trimesh.Trimesh], voxel_size: float, band: float) -> SDFGrid:
    """Sample the union's signed distance on a grid (float16) spanning the meshes plus ``band`` of free space."""
    lo = np.min([m.bounds[0] for m in meshes], axis=0) - band - voxel_size
    hi = np.max([m.bounds[1] for m in meshes], axis=0) + band + voxel_size
    shape = tuple(int(n) for n in np.ceil((hi - lo) / voxel_size) + 1)
    axes = [lo[i] + voxel_size * np.arange(shape[i]) for i in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    values = mesh_signed_distance(meshes, nodes).reshape(shape)
    return SDFGrid(values.astype(np.float16), lo.astype(np.float32), np.float32(voxel_size))


def covering_spheres(grid: SDFGrid, cube: float) -> np.ndarray:
    """Spheres ``(S, 4)`` (centre xyz, radius; metres) covering every point where the trilinear grid lookup
    can be below ``margin``, once ``margin`` is added to each radius.

    Nodes within one voxel of the geometry are grouped by cubes of side ``cube``; each group's sphere
    encloses its nodes. Larger cubes mean fewer bucket walks but more points per walk (the Warp
    backend picks the sizes per device). The radius also carries one cell diagonal: a lookup below ``margin`` has a cell
    corner below ``margin``, which lies within ``margin`` of the geometry (the values are distances).
    """
    h = float(grid.voxel_size)
    idx = np.argwhere(np.asarray(grid.values, np.float32) < h)
    if len(idx) == 0:
        return np.zeros((0, 4), dtype=np.float32)
    pos = grid.origin.astype(np.float64) + idx * h
    cell = np.floor(pos / cube).astype(np.int64)
    cell -= cell.min(axis=0)
    span = cell.max(axis=0) + 1  # one int64 per cube, in the rows' lexicographic order (a 1-D unique is fast)
    _, group = np.unique((cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2], return_inverse=True)
    by_group = np.argsort(group, kind="stable")
    pos, group = pos[by_group], group[by_group]
    starts = np.flatnonzero(np.diff(group, prepend=-1))  # each group's first row
    centre = (np.minimum.reduceat(pos, starts) + np.maximum.reduceat(pos, starts)) / 2
    radius = np.maximum.reduceat(np.linalg.norm(pos - centre[group], axis=1), starts)
    radius += 2 * h * np.sqrt(3) + 1e-4  # geometry within h of a node, + one cell diagonal, + float16 slack
    order = np.argsort(-centre[:, 2], kind="stable")  # nearest the grasp centre (largest z) first: hits come early
    return np.concatenate([centre, radius[:, None]], axis=1)[order].astype(np.float32)


def _cache_key(gripper) -> str:
    def rounded(a) -> bytes:  # to 0.1 um, -0.0 made 0.0: the last bits of computed coordinates differ between
        return (np.round(np.asarray(a, dtype=np.float64), 7) + 0.0).tobytes()  # NumPy/BLAS builds

    h = hashlib.sha256()
    settings = (FORMAT_VERSION, float(gripper.voxel_size), float(gripper.band))  # no NumPy scalar repr
    h.update(repr(settings).encode())
    for group in (gripper.fixed_parts, gripper.finger_parts):
        h.update(b"|group|")
        for m in group:
            h.update(rounded(m.vertices))  # another machine must not rebuild (or miss a carried cache)
            h.update(np.asarray(m.faces, dtype=np.int64).tobytes())
    h.update(rounded(gripper.finger_table()))
    h.update(repr(float(gripper.max_width)).encode())
    return h.hexdigest()[:20]


def _far_grid() -> SDFGrid:
    """A grid that is 1 m from everything: the finger of a gripper that has none. Its box is a micrometre
    cube at the grasp frame's origin, so that the JAX backend's box cull passes (almost) no point to it (a
    1 m box kept 44 % of the pairs of a one-mesh gripper)."""
    return SDFGrid(np.ones((2, 2, 2), np.float16), np.zeros(3, np.float32), np.float32(1e-6))


def build_gripper_sdf(gripper) -> GripperSDF:
    """Build (or load from the cache) a gripper's grids. A damaged cache file is rebuilt, and an unwritable
    cache folder leaves the grids in memory only (each with a warning naming the file or folder)."""
    path = cache_dir() / f"{gripper.name}-{_cache_key(gripper)}.npz"
    if path.exists():
        try:
            with np.load(path) as z:
                return _unpack(z)
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as err:  # truncated, empty, bad CRC
            log.warning("the grid cache file %s is damaged (%s: %s); rebuilding it", path, type(err).__name__, err)
    log.info("building SDF grids for %s (voxel %.4f m)", gripper.name, gripper.voxel_size)
    fixed = build_grid(list(gripper.fixed_parts), gripper.voxel_size, gripper.band)
    if gripper.finger_parts:
        finger = build_grid(list(gripper.finger_parts), gripper.voxel_size, gripper.band)
    else:
        finger = _far_grid()
    sdf = GripperSDF(fixed, finger, gripper.finger_table().astype(np.float32), np.float32(gripper.max_width),
                     np.float32(gripper.band))
    _save(path, sdf)
    return sdf


_UNWRITABLE: set[Path] = set()  # cache folders already warned about


def _save(path: Path, sdf: GripperSDF) -> None:
    """Into the cache through a file of this thread's own, renamed into place: concurrent builders of one
    gripper (same grids) never read a half-written file; an unwritable folder is warned about once."""
    tmp = path.with_name(f".{path.stem}.{os.getpid()}-{threading.get_ident()}-{uuid.uuid4().hex[:8]}.npz")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(tmp, **_pack(sdf))
        os.replace(tmp, path)
    except OSError as err:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if path.parent not in _UNWRITABLE:
            _UNWRITABLE.add(path.parent)
            log.warning("the grid cache folder %s is not writable (%s); grids are kept in memory only "
                        "(set SELGRASP_CACHE_DIR to a writable folder)", path.parent, err.strerror or err)


def _pack(sdf: GripperSDF) -> dict:
    out = {}
    for name in ("fixed", "finger"):
        grid = getattr(sdf, name)
        out |= {f"{name}_values": grid.values, f"{name}_origin": grid.origin, f"{name}_voxel": grid.voxel_size}
    for name in ("finger_offsets", "max_width", "band"):
        out[name] = getattr(sdf, name)
    return out


def _unpack(z) -> GripperSDF:
    grids = {n: SDFGrid(z[f"{n}_values"], z[f"{n}_origin"], z[f"{n}_voxel"][()]) for n in ("fixed", "finger")}
    return GripperSDF(grids["fixed"], grids["finger"], z["finger_offsets"], z["max_width"][()], z["band"][()])
