"""Grasp files of other tools, converted once at the boundary, for a given gripper.

graspnetAPI rows (GraspNet-1Billion), 17 floats each:
    [score, width, height, depth, R (9, row-major), t (3), object_id]
    frame: +x approach, +y closing (width) axis, z = x cross y; t is the grasp point and the fingertips reach
    ``depth`` past it along the approach (graspnetAPI draws them there). Ours: +z approach, +x closing, origin
    at the gripper base, so R_ours = [R_gn y, R_gn z, R_gn x] (columns). Written: t = our grasp centre (origin +
    tcp_depth z) and depth = the gripper's fingertip depth at the grasp's width less tcp_depth, so the fingertips
    are drawn where they are; read: the origin is put where our fingertips reach t + depth x, which round-trips
    exactly and places other tools' grasps by their fingertips. ``height`` has no counterpart (written as given,
    default the 2F-140 pad width 0.03 m).
Contact-GraspNet-style npz: ``pred_grasps_cam`` (G, 4, 4) in the camera frame (z approach, x closing, origin
    at the gripper base, as ours), ``scores`` (G,), ``gripper_openings`` (G,) metres and ``contact_pts`` (G, 3):
    the contact on the -x pad (Contact-GraspNet's predicted point; the other pad closes from it along +x).
    Written with our poses and our pads' contact; read: where ``contact_pts`` is given, the pose is re-anchored
    so that our gripper's pads close on that contact along the file's approach and closing axes (another
    gripper's base offset, e.g. a Franka's 0.1034 m, does not carry over), else the poses are taken as they are.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .robot.gripper import GripperModel
from .transforms import check_rigid_poses


def to_graspnet_rows(poses, widths, scores, gripper: GripperModel, height: float = 0.03,
                     object_id: int = -1) -> np.ndarray:
    """``(G, 17)`` graspnetAPI rows from our ``poses (G, 4, 4)``, ``widths (G,)`` m, ``scores (G,)`` of
    ``gripper`` (its ``tcp_depth`` and fingertip depth)."""
    T = check_rigid_poses(poses)
    G = len(T)
    widths = np.broadcast_to(np.asarray(widths, np.float64), G)
    R = T[:, :3, :3]
    R_gn = np.stack([R[:, :, 2], R[:, :, 0], R[:, :, 1]], axis=-1)  # columns: approach, closing, x cross y
    rows = np.empty((G, 17))
    rows[:, 0] = np.broadcast_to(scores, G)
    rows[:, 1] = widths
    rows[:, 2], rows[:, 16] = height, object_id
    rows[:, 3] = gripper.fingertip_depth(widths) - gripper.tcp_depth
    rows[:, 4:13] = R_gn.reshape(G, 9)
    rows[:, 13:16] = T[:, :3, 3] + gripper.tcp_depth * R[:, :, 2]
    return rows


def from_graspnet_rows(rows, gripper: GripperModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(poses (G, 4, 4), widths (G,), scores (G,))`` of ``gripper`` from graspnetAPI rows ``(G, 17)``: each
    pose puts the fingertips where the row's are (t + depth along its approach)."""
    rows = np.asarray(rows, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] != 17:
        raise ValueError(f"rows: expected graspnetAPI grasp rows of shape (G, 17), got {rows.shape}")
    if np.any(rows[:, 1] < 0) or np.any(rows[:, 1] > gripper.max_width + 1e-6):
        raise ValueError(f"rows: widths (column 1) must lie in [0, {gripper.max_width}] m for {gripper.name}, got "
                         f"{rows[:, 1].min():.4f}-{rows[:, 1].max():.4f}")
    R_gn = rows[:, 4:13].reshape(-1, 3, 3)
    R = np.stack([R_gn[:, :, 1], R_gn[:, :, 2], R_gn[:, :, 0]], axis=-1)
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :3] = R
    back = gripper.fingertip_depth(np.clip(rows[:, 1], 0.0, gripper.max_width)) - rows[:, 3]  # origin to t
    poses[:, :3, 3] = rows[:, 13:16] - back[:, None] * R[:, :, 2]
    return check_rigid_poses(poses, "rows (rotation part)"), rows[:, 1].copy(), rows[:, 0].copy()


def contact_points(poses, widths, gripper: GripperModel) -> np.ndarray:
    """``(G, 3)``: where the -x pad of ``gripper`` touches at each grasp (poses ``(G, 4, 4)``, widths m)."""
    T = check_rigid_poses(poses)
    widths = np.broadcast_to(np.asarray(widths, np.float64), len(T))
    centre = T[:, :3, 3] + gripper.pad_depth(widths)[:, None] * T[:, :3, 2]
    return centre - 0.5 * widths[:, None] * T[:, :3, 0]


def save_contact_graspnet(path, poses, widths, scores, gripper: GripperModel) -> None:
    """Write a Contact-GraspNet-style npz (see the module docstring)."""
    T = check_rigid_poses(poses)
    widths = np.asarray(widths, np.float64)
    np.savez(path, pred_grasps_cam=T, scores=np.asarray(scores, np.float64), gripper_openings=widths,
             contact_pts=contact_points(T, widths, gripper))


def load_contact_graspnet(path, gripper: GripperModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(poses (G, 4, 4), widths (G,), scores (G,))`` of ``gripper`` from a Contact-GraspNet-style npz with flat
    arrays (see the module docstring for ``contact_pts``)."""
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
            contacts = data["contact_pts"].astype(np.float64) if "contact_pts" in data.files else None
        except ValueError as err:
            if "allow_pickle" not in str(err):
                raise
            raise ValueError(f"{path}: holds per-segment dicts (pickled object arrays), as Contact-GraspNet's "
                             f"own files do; this reader takes flat arrays: save one segment's arrays") from None
    if widths.shape != (len(poses),) or scores.shape != (len(poses),):
        raise ValueError(f"{path}: expected gripper_openings and scores of shape ({len(poses)},), got "
                         f"{widths.shape} and {scores.shape}")
    if contacts is not None:
        if contacts.shape != (len(poses), 3):
            raise ValueError(f"{path}: expected contact_pts of shape ({len(poses)}, 3), got {contacts.shape}")
        poses = poses.copy()
        poses[:, :3, 3] += contacts - contact_points(poses, widths, gripper)  # our pads on the file's contact
    return poses, widths, scores
