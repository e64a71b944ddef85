"""Per-grasp and dense baselines that users of the field would otherwise run (benchmarks only).

- ``trimesh_loop``: the paper's method, grasp by grasp: exact signed distance of every point to the gripper
  mesh (``trimesh.proximity.signed_distance``, positive inside), collide if any point is inside.
- ``open3d_loop``: grasp by grasp, ``RaycastingScene.compute_occupancy`` of every point.
- ``dense_boxes``: graspnet-baseline's ModelFreeCollisionDetector style: every point in every grasp frame in
  one NumPy array (chunked here, so large rows finish instead of running out of memory), tested against the
  gripper's boxes. Exact for the built-in grippers, whose parts are boxes; ``tolerance`` grows (> 0) or
  shrinks (< 0) every box, which the benchmark uses to bound the grid kernels' verdicts.
All three take the gripper at each grasp's width (parts built once per distinct width).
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
