"""A printer-like benchmark scene and grasps aimed at its object (benchmarks only; the simulator of a later
issue makes the real one).

World frame: bed centre at the origin, z up, the open front towards -y. Sizes follow an Ender-3 with an
enclosure (FACTS.md section 7): bed plate 0.235 m square, frame posts 0.465 m tall, gantry bar at 0.25 m,
back wall at y = +0.20. The object is a 0.06 m x 0.10 m cylinder with a box beside it, on the bed.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation


def _box(x0, x1, y0, y1, z0, z1):
    b = trimesh.creation.box(extents=(x1 - x0, y1 - y0, z1 - z0))
    b.apply_translation(((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2))
    return b


def printer_meshes() -> list[trimesh.Trimesh]:
    return [
        _box(-0.1175, 0.1175, -0.1175, 0.1175, -0.004, 0.0),      # bed plate
        _box(-0.24, -0.22, -0.02, 0.02, -0.05, 0.465),           # left post
        _box(0.22, 0.24, -0.02, 0.02, -0.05, 0.465),             # right post
        _box(-0.22, 0.22, -0.01, 0.01, 0.23, 0.27),              # gantry bar (x axis)
        _box(-0.24, 0.24, 0.20, 0.205, -0.05, 0.465),            # back wall
        _box(-0.245, -0.24, -0.2, 0.205, -0.05, 0.465),          # side walls
        _box(0.24, 0.245, -0.2, 0.205, -0.05, 0.465),
    ]


def object_meshes() -> list[trimesh.Trimesh]:
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.10)
    cyl.apply_translation((0.0, -0.05, 0.05))
    return [cyl, _box(0.05, 0.09, -0.07, -0.03, 0.0, 0.04)]


def scene_points(n: int, seed: int = 0, object_share: float = 0.2) -> np.ndarray:
    """``(n, 3)`` points sampled on the scene surfaces (``object_share`` of them on the object), metres."""
    rng = np.random.default_rng(seed)
    n_obj = int(round(n * object_share))
    out = []
    for meshes, k in ((object_meshes(), n_obj), (printer_meshes(), n - n_obj)):
        mesh = trimesh.util.concatenate(meshes)
        pts, _ = trimesh.sample.sample_surface(mesh, k, seed=int(rng.integers(1 << 31)))
        out.append(pts)
    pts = np.concatenate(out)
    return pts[rng.permutation(len(pts))]


WIDTHS = np.array([0.07, 0.10, 0.14])  # wider than the 0.06 m cylinder, as a grasp generator would propose


def aimed_grasps(g: int, tcp_depth: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(g, 4, 4)`` poses ``T_world_grasp`` whose grasp centre lies within 2 cm of the cylinder's axis,
    approaching from the front or from above (as a wrist camera looking into the printer would propose),
    and ``(g,)`` widths."""
    rng = np.random.default_rng(seed)
    centres = np.array([0.0, -0.05, 0.0]) + rng.uniform([-0.02, -0.02, 0.06], [0.02, 0.02, 0.10], (g, 3))
    # approach directions: a cone of about 30 deg around +y (from the open front) or -z (from above)
    front = rng.random(g) < 0.5
    base = np.where(front[:, None], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0])
    approach = base + rng.normal(0, 0.3, (g, 3))
    approach /= np.linalg.norm(approach, axis=1, keepdims=True)
    helper = np.where(np.abs(approach[:, 2:3]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    x = np.cross(helper, approach)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    angle = np.where(front, rng.normal(0, 0.35, g), rng.uniform(0, np.pi, g))  # front: fingers kept level
    spin = Rotation.from_rotvec(approach * angle[:, None]).as_matrix()
    x = np.einsum("gij,gj->gi", spin, x)
    y = np.cross(approach, x)
    poses = np.tile(np.eye(4), (g, 1, 1))
    poses[:, :3, 0], poses[:, :3, 1], poses[:, :3, 2] = x, y, approach
    poses[:, :3, 3] = centres - tcp_depth * approach
    return poses, WIDTHS[rng.integers(0, len(WIDTHS), g)]
