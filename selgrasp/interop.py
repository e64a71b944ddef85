"""Grasp files of other tools, converted once at the boundary.

graspnetAPI rows (GraspNet-1Billion), 17 floats each:
    [score, width, height, depth, R (9, row-major), t (3), object_id]
    frame: +x approach, +y closing (width) axis, z = x cross y; t is the grasp centre (between the pads).
    Ours: +z approach, +x closing, origin at the gripper base, so R_ours = [R_gn y, R_gn z, R_gn x] (columns)
    and origin = t - tcp_depth * approach. ``height`` and ``depth`` have no counterpart: they are written as
    given (defaults: the 2F-140 pad width 0.03 m, depth 0.02 m) and ignored on reading.
Contact-GraspNet-style npz: ``pred_grasps_cam`` (G, 4, 4) in the camera frame (z approach, x closing, origin
    at the gripper base, as ours), ``scores`` (G,), ``gripper_openings`` (G,) metres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .transforms import check_rigid_poses


def to_graspnet_rows(poses, widths, scores, tcp_depth: float, height: float = 0.03, depth: float = 0.02,
                     object_id: int = -1) -> np.ndarray:
    """``(G, 17)`` graspnetAPI rows from our ``poses (G, 4, 4)``, ``widths (G,)`` m, ``scores (G,)``."""
    T = check_rigid_poses(poses)
    G = len(T)
    R = T[:, :3, :3]
    R_gn = np.stack([R[:, :, 2], R[:, :, 0], R[:, :, 1]], axis=-1)  # columns: approach, closing, x cross y
    centre = T[:, :3, 3] + tcp_depth * R[:, :, 2]
    rows = np.empty((G, 17))
    rows[:, 0] = np.broadcast_to(scores, G)
    rows[:, 1] = np.broadcast_to(widths, G)
    rows[:, 2], rows[:, 3], rows[:, 16] = height, depth, object_id
    rows[:, 4:13] = R_gn.reshape(G, 9)
    rows[:, 13:16] = centre
    return rows


def from_graspnet_rows(rows, tcp_depth: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(poses (G, 4, 4), widths (G,), scores (G,))`` in our convention from graspnetAPI rows ``(G, 17)``."""
    rows = np.asarray(rows, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] != 17:
        raise ValueError(f"rows: expected graspnetAPI grasp rows of shape (G, 17), got {rows.shape}")
    R_gn = rows[:, 4:13].reshape(-1, 3, 3)
    R = np.stack([R_gn[:, :, 1], R_gn[:, :, 2], R_gn[:, :, 0]], axis=-1)
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :3] = R
    poses[:, :3, 3] = rows[:, 13:16] - tcp_depth * R[:, :, 2]
    return check_rigid_poses(poses, "rows (rotation part)"), rows[:, 1].copy(), rows[:, 0].copy()


def save_contact_graspnet(path, poses, widths, scores) -> None:
    """Write a Contact-GraspNet-style npz (see the module docstring)."""
    T = check_rigid_poses(poses)
    np.savez(path, pred_grasps_cam=T, scores=np.asarray(scores, np.float64), gripper_openings=np.asarray(widths))


def load_contact_graspnet(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(poses (G, 4, 4), widths (G,), scores (G,))`` from a Contact-GraspNet-style npz with flat arrays."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"path: file not found: {path}")
    with np.load(path, allow_pickle=False) as data:
        missing = {"pred_grasps_cam", "scores", "gripper_openings"} - set(data.files)
        if missing:
            raise ValueError(f"{path}: missing arrays {sorted(missing)}; found {sorted(data.files)}")
        try:
            poses = check_rigid_poses(data["pred_grasps_cam"], f"{path}: pred_grasps_cam")
            widths, scores = data["gripper_openings"].astype(np.float64), data["scores"].astype(np.float64)
        except ValueError as err:
            if "allow_pickle" not in str(err):
                raise
            raise ValueError(f"{path}: holds per-segment dicts (pickled object arrays), as Contact-GraspNet's "
                             f"own files do; this reader takes flat arrays: save one segment's arrays") from None
    if widths.shape != (len(poses),) or scores.shape != (len(poses),):
        raise ValueError(f"{path}: expected gripper_openings and scores of shape ({len(poses)},), got "
                         f"{widths.shape} and {scores.shape}")
    return poses, widths, scores
