"""Per-grasp and dense baselines that users of the field would otherwise run (benchmarks only).

- ``trimesh_loop``: the paper's method, grasp by grasp: exact signed distance of every point to the gripper
  mesh (``trimesh.proximity.signed_distance``, positive inside), collide if any point is inside.
- ``open3d_loop``: grasp by grasp, ``RaycastingScene.compute_occupancy`` of every point.
- ``dense_boxes``: every point in every grasp frame (chunked, so large rows finish instead of running out of
  memory), tested against the gripper's boxes. Exact for the built-in grippers, whose parts are boxes: the
  benchmark's oracle; ``tolerance`` grows (> 0) or shrinks (< 0) every box, which bounds the grid kernels'
  verdicts.
- ``graspnet_detector``: the algorithm of graspnet-baseline's ``ModelFreeCollisionDetector`` (reimplemented
  from its description, for our gripper's boxes): the cloud voxel-downsampled (5 mm), every point in every
  grasp frame in one dense array, a mask per gripper box, and a grasp colliding when the points inside its
  boxes exceed ``collision_thresh`` of the boxes' volume counted in voxels (its default 0.05; 0: any point).
All take the gripper at each grasp's width (parts built once per distinct width).
"""

from __future__ import annotations

import functools
import time

import numpy as np


def _grasp_frame(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    return (points - pose[:3, 3]) @ pose[:3, :3]


@functools.cache
def _parts(gripper, width: float):
    return gripper.collision_parts(width)


def _timed_loop(per_grasp, poses, widths, points, budget_s: float):
    """Run ``per_grasp`` grasp by grasp until ``budget_s`` is spent (at least one grasp).
    Returns (verdicts of the grasps done, seconds per grasp)."""
    out = []
    start = time.perf_counter()
    for pose, width in zip(poses, widths, strict=True):
        out.append(per_grasp(pose, float(width), points))
        if time.perf_counter() - start > budget_s:
            break
    return np.array(out, dtype=bool), (time.perf_counter() - start) / len(out)


def trimesh_loop(gripper, poses, widths, points, budget_s: float = 10.0):
    import trimesh

    def per_grasp(pose, width, pts):
        q = _grasp_frame(pose, pts)
        return any((trimesh.proximity.signed_distance(p, q) > 0).any() for p in _parts(gripper, width))

    return _timed_loop(per_grasp, poses, widths, points, budget_s)


@functools.cache
def _o3d_scenes(gripper, width: float):
    import open3d as o3d

    scenes = []
    for part in _parts(gripper, width):  # one scene per part: parity is only right for one closed shell
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(np.asarray(part.vertices, np.float32)),
                            o3d.core.Tensor(np.asarray(part.faces, np.uint32)))
        scenes.append(scene)
    return scenes


def open3d_loop(gripper, poses, widths, points, budget_s: float = 10.0):
    import open3d as o3d

    def per_grasp(pose, width, pts):
        q = o3d.core.Tensor(_grasp_frame(pose, pts).astype(np.float32))
        return any(s.compute_occupancy(q).numpy().any() for s in _o3d_scenes(gripper, width))

    return _timed_loop(per_grasp, poses, widths, points, budget_s)


def _boxes(gripper, width: float) -> np.ndarray:
    parts = _parts(gripper, width)
    for p in parts:
        if abs(p.volume - np.prod(p.extents)) > 1e-9:
            raise ValueError(f"dense_boxes needs box-shaped parts; {gripper.name} has a part that is not a box")
    return np.array([p.bounds for p in parts])  # (parts, 2, 3)


def dense_boxes(gripper, poses, widths, points, tolerance: float = 0.0, chunk_pairs: int = 1 << 22):
    """``(G,)`` bool: some point inside some part box grown by ``tolerance`` metres."""
    out = np.zeros(len(poses), dtype=bool)
    step = max(1, chunk_pairs // max(len(points), 1))
    for w in np.unique(widths):
        boxes = _boxes(gripper, float(w))
        idx = np.flatnonzero(widths == w)
        for i in range(0, len(idx), step):
            sel = idx[i:i + step]
            q = np.einsum("gnj,gji->gni", points[None] - poses[sel, None, :3, 3], poses[sel, :3, :3])
            hit = np.zeros(q.shape[:2], dtype=bool)
            for lo, hi in boxes:
                hit |= np.all((q > lo - tolerance) & (q < hi + tolerance), axis=-1)
            out[sel] = hit.any(axis=1)
    return out


def voxel_downsample(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """The mean of the points in each occupied voxel (as Open3D's ``voxel_down_sample``), ``(M, 3)``."""
    keys = np.floor(points / voxel_size).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse.ravel(), points)
    return sums / counts[:, None]


def graspnet_detector(gripper, poses, widths, points, voxel_size: float = 0.005, collision_thresh: float = 0.05):
    """``(G,)`` bool, graspnet-baseline's model-free detector (see the module's note): one dense
    ``(G, M, 3)`` float32 array of the downsampled cloud in every grasp frame, as the original holds."""
    cloud = voxel_downsample(np.asarray(points, np.float64), voxel_size).astype(np.float32)
    out = np.zeros(len(poses), dtype=bool)
    for w in np.unique(widths):
        idx = np.flatnonzero(widths == w)
        boxes = _boxes(gripper, float(w)).astype(np.float32)
        R, t = poses[idx, :3, :3].astype(np.float32), poses[idx, :3, 3].astype(np.float32)
        targets = np.einsum("gnj,gji->gni", cloud[None] - t[:, None], R)  # (G, M, 3): the detector's memory
        inside = np.zeros(targets.shape[:2], dtype=bool)
        for lo, hi in boxes:
            inside |= np.all((targets > lo) & (targets < hi), axis=-1)
        volume = np.sum(np.prod(boxes[:, 1] - boxes[:, 0], axis=1)) / voxel_size**3  # the boxes, in voxels
        out[idx] = inside.sum(axis=1) / volume > collision_thresh
    return out
