"""Gripper models: collision geometry as watertight parts in the grasp frame, and their SDF grids.

Grasp frame (selgrasp's one convention, as in 6-DOF GraspNet / Contact-GraspNet / GraspGen): origin at the
gripper base (mount face), +z approach, +x closing axis. A two-finger gripper is a set of *fixed* parts plus
one *finger* (in the finger frame: inner closing face on x = 0, body at x >= 0), placed at
``finger_offset(width)`` for the +x finger and mirrored (x -> -x) for the -x finger.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from collections.abc import Callable, Sequence

import numpy as np
import trimesh

from ..shapes import pad_rows, padded_size
from ..types import WIDTH_ROUNDING, GripperSDF

FINGER_TABLE_SIZE = 65  # widths at which finger_offset is tabulated for the kernels
MIRROR_X = np.diag([-1.0, 1.0, 1.0, 1.0])
MAX_SPAN = 1.0  # m: no gripper mesh is larger; one that is is in the wrong units (millimetres)


def _translation(offset) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = offset
    return T


def _as_tuple(meshes) -> tuple[trimesh.Trimesh, ...]:
    return (meshes,) if isinstance(meshes, trimesh.Trimesh) else tuple(meshes)


def _no_finger(widths: np.ndarray) -> np.ndarray:
    return np.zeros((len(widths), 3))


@dataclasses.dataclass(frozen=True, eq=False)
class GripperModel:
    """A gripper's collision geometry.

    name:          identifier (used in cache keys and reports)
    fixed_parts:   watertight meshes in the grasp frame that do not move with the opening, metres
    finger_parts:  watertight meshes of the +x finger in the finger frame (empty for a fixed-opening gripper)
    finger_offset: widths (K,) metres -> (K, 3) origin of the +x finger frame in the grasp frame
    max_width:     largest opening (distance between the pads), metres
    tcp_depth:     distance from the base origin to the grasp centre along +z, metres
    voxel_size:    node spacing of the SDF grids, metres
    band:          free space kept around the geometry in the grids: the largest usable margin, metres
    """

    name: str
    fixed_parts: tuple[trimesh.Trimesh, ...]
    finger_parts: tuple[trimesh.Trimesh, ...]
    finger_offset: Callable[[np.ndarray], np.ndarray]
    max_width: float
    tcp_depth: float
    voxel_size: float = 0.0015
    band: float = 0.02

    def __post_init__(self):
        if not self.max_width > 0:
            raise ValueError(f"max_width: expected > 0 metres, got {self.max_width}")
        if not (self.voxel_size > 0 and self.band > 0):
            raise ValueError(f"voxel_size and band: expected > 0, got {self.voxel_size}, {self.band}")
        if not self.fixed_parts and not self.finger_parts:
            raise ValueError("a gripper needs at least one collision part")
        span = max(float(np.max(p.extents)) for p in (*self.fixed_parts, *self.finger_parts))
        if span > MAX_SPAN:
            raise ValueError(f"{self.name}: a collision mesh spans {span:g} m, more than any gripper ({MAX_SPAN} m): "
                             "meshes must be in metres (one in millimetres? scale it by 0.001, or give "
                             "units: mm in a gripper file)")

    # -- constructors ---------------------------------------------------------------------------------------

    @classmethod
    def from_parts(
        cls,
        body: trimesh.Trimesh | Sequence[trimesh.Trimesh],
        finger: trimesh.Trimesh | Sequence[trimesh.Trimesh],
        finger_offset: Callable[[np.ndarray], np.ndarray],
        max_width: float,
        tcp_depth: float,
        name: str = "custom",
        voxel_size: float = 0.0015,
        band: float = 0.02,
    ) -> GripperModel:
        """A gripper whose fingers move: body mesh(es) in the grasp frame, finger mesh(es) in the finger frame
        (inner face on x = 0, body at x >= 0) and ``finger_offset(widths (K,)) -> (K, 3)`` placing the +x
        finger's frame in the grasp frame (e.g. ``lambda w: np.stack([w / 2, 0 * w, 0.1 + 0 * w], -1)``)."""
        return cls(name, _as_tuple(body), _as_tuple(finger), finger_offset, float(max_width), float(tcp_depth),
                   voxel_size, band)

    @classmethod
    def from_mesh(
        cls,
        mesh_or_path: trimesh.Trimesh | str | os.PathLike,
        max_width: float,
        tcp_depth: float | None = None,
        name: str | None = None,
        voxel_size: float = 0.002,
        band: float = 0.02,
    ) -> GripperModel:
        """A gripper at one fixed opening from a user's mesh (grasp frame, metres).

        Real meshes are accepted as they come: duplicate vertices are merged, and each connected shell gets
        its own robust inside test (multi-ray parity with a majority vote), so open seams and several shells
        are fine. ``tcp_depth`` defaults to the middle of the mesh's z extent.
        """
        if isinstance(mesh_or_path, trimesh.Trimesh):
            mesh = mesh_or_path.copy()
        else:
            mesh = trimesh.load(mesh_or_path, force="mesh")
        if len(mesh.faces) == 0:
            raise ValueError(f"mesh_or_path: the mesh has no faces ({mesh_or_path!r})")
        mesh.merge_vertices()
        labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(mesh.faces))
        groups = [np.flatnonzero(labels == k) for k in range(labels.max() + 1)]
        shells = tuple(mesh.submesh([f for f in groups if len(f) >= 4], append=False)) or (mesh,)
        depth = float(mesh.bounds[:, 2].mean()) if tcp_depth is None else float(tcp_depth)
        return cls(name or "mesh", shells, (), _no_finger, float(max_width), depth, voxel_size, band)

    # -- geometry ------------------------------------------------------------------------------------------

    def check_width(self, width: float) -> float:
        """``width`` (m) as a float in [0, max_width]; within ``WIDTH_ROUNDING`` of a bound it is clipped to it
        (the generators' float32 widths: 0.14 in float32 is 0.14 + 6e-10)."""
        width = float(width)
        if not -WIDTH_ROUNDING <= width <= self.max_width + WIDTH_ROUNDING:
            raise ValueError(f"width: expected 0 <= width <= max_width = {self.max_width}, got {width}")
        return min(max(width, 0.0), self.max_width)

    def finger_transforms(self, width: float) -> tuple[np.ndarray, np.ndarray]:
        """``(T_grasp_finger_plus, T_grasp_finger_minus)`` at opening ``width`` (the second one mirrors x)."""
        offset = np.asarray(self.finger_offset(np.array([self.check_width(width)])))[0]
        plus = _translation(offset)
        return plus, MIRROR_X @ plus

    def collision_parts(self, width: float | None = None) -> list[trimesh.Trimesh]:
        """Watertight collision meshes in the grasp frame at opening ``width`` (default ``max_width``)."""
        width = self.max_width if width is None else width
        parts = [p.copy() for p in self.fixed_parts]
        for T in self.finger_transforms(width):
            for f in self.finger_parts:
                m = f.copy()
                m.apply_transform(T)  # trimesh re-orients faces for the mirror, so the normals stay outward
                parts.append(m)
        return parts

    def collision_mesh(self, width: float | None = None) -> trimesh.Trimesh:
        """All collision parts at ``width`` in one mesh, for display (concatenated, not a boolean union)."""
        return trimesh.util.concatenate(self.collision_parts(width))

    def hull_vertices(self) -> tuple[np.ndarray, np.ndarray]:
        """Convex-hull vertices of the fixed parts ``(F, 3)`` (grasp frame) and of the +x finger ``(V, 3)``
        (finger frame): enough to find the gripper's extreme points along any direction exactly."""

        def hull(parts):
            if not parts:
                return np.zeros((0, 3))
            return np.concatenate([np.asarray(p.convex_hull.vertices) for p in parts])

        return hull(self.fixed_parts), hull(self.finger_parts)

    def finger_table(self) -> np.ndarray:
        """(K, 3) ``finger_offset`` at K widths evenly spaced over [0, max_width] (what the kernels use)."""
        widths = np.linspace(0.0, self.max_width, FINGER_TABLE_SIZE)
        table = np.asarray(self.finger_offset(widths), dtype=np.float64)
        if table.shape != (FINGER_TABLE_SIZE, 3):
            raise ValueError(f"finger_offset: expected (K,) -> (K, 3), got shape {table.shape}")
        return table

    def pad_depth(self, widths) -> np.ndarray:
        """``(K,)`` m: how far along +z from the base the pads' centres are at openings ``widths (K,)`` (the pad
        is the first finger part; the grasp centre of a fixed-opening gripper: ``tcp_depth``)."""
        widths = np.atleast_1d(np.asarray(widths, np.float64))
        if not self.finger_parts:
            return np.full(widths.shape, self.tcp_depth)
        centre = float(self.finger_parts[0].bounds[:, 2].mean())
        return np.asarray(self.finger_offset(widths), np.float64)[:, 2] + centre

    def fingertip_depth(self, widths) -> np.ndarray:
        """``(K,)`` m: how far along +z from the base the fingertips reach at openings ``widths (K,)`` (a
        fixed-opening gripper: its mesh's farthest point)."""
        widths = np.atleast_1d(np.asarray(widths, np.float64))
        if not self.finger_parts:
            return np.full(widths.shape, max(float(p.bounds[1, 2]) for p in self.fixed_parts))
        tip = max(float(p.bounds[1, 2]) for p in self.finger_parts)
        return np.asarray(self.finger_offset(widths), np.float64)[:, 2] + tip

    def in_pad_sweep(self, pose, width: float, points) -> np.ndarray:
        """``(M, 3)``: those of ``points (N, 3)`` (frame of ``pose (4, 4)``, T_frame_grasp, m) in the box the pads
        sweep as they close from ``width`` (m), in the grasp frame: across the pads' faces, over the first finger
        part's extent along y and z. A gripper without moving fingers has no sweep: ``(0, 3)``."""
        pose, points = np.asarray(pose, np.float64), np.asarray(points, np.float64)
        if pose.shape != (4, 4) or points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"pose, points: expected (4, 4) and (N, 3), got {pose.shape} and {points.shape}")
        local = (points - pose[:3, 3]) @ pose[:3, :3]
        if not self.finger_parts:
            return local[:0]
        offset = np.asarray(self.finger_offset(np.array([width])), np.float64)[0]
        pad = self.finger_parts[0].bounds  # finger frame: inner face on x = 0
        inside = ((np.abs(local[:, 0]) < offset[0]) & (local[:, 1] > offset[1] + pad[0, 1])
                  & (local[:, 1] < offset[1] + pad[1, 1]) & (local[:, 2] > offset[2] + pad[0, 2])
                  & (local[:, 2] < offset[2] + pad[1, 2]))
        return local[inside]

    def closed_widths(self, poses, widths, points) -> np.ndarray:
        """``(G,)`` m: the opening at which the pads, closing from ``widths (G,)`` at ``poses (G, 4, 4)``
        (T_frame_grasp), stop on ``points (N, 3)`` (same frame, m): the points' extent across the pads (along x)
        among those in the box the pads sweep (the first finger part's extent along y and z at the grasp's
        opening), at most the opening; 0 where no point is there (the hand closes fully). A fixed opening
        does not close: ``widths``. G and N are padded to powers of two (few compiled kernels)."""
        poses, widths, points = (np.asarray(a, np.float64) for a in (poses, widths, points))
        if poses.ndim != 3 or poses.shape[1:] != (4, 4) or widths.shape != poses.shape[:1]:
            raise ValueError(f"poses, widths: expected (G, 4, 4) and (G,), got {poses.shape} and {widths.shape}")
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points: expected (N, 3) metres, got shape {points.shape}")
        if not self.finger_parts:
            return widths
        from ..kernels.closing import closed_opening  # JAX: loaded when first needed

        g, n = padded_size(len(poses)), padded_size(len(points))
        closed = closed_opening(*(pad_rows(a.astype(np.float32), size, fill) for a, size, fill in (
            (poses, g, np.eye(4)), (widths, g, 0.0), (points, n, 0.0))), np.arange(n) < len(points), self.sdf(),
            np.asarray(self.finger_parts[0].bounds, np.float32))
        return np.asarray(closed, np.float64)[: len(poses)]

    def sdf(self) -> GripperSDF:
        """The gripper's SDF grids and covering spheres, built once (seconds) and cached on disk."""
        return _sdf_of(self)


@functools.lru_cache(maxsize=16)
def _sdf_of(gripper: GripperModel) -> GripperSDF:
    from ..kernels.sdf_build import build_gripper_sdf

    return build_gripper_sdf(gripper)
