"""A pinhole RGB-D camera in the MuJoCo cell: colour, metric depth and per-object segmentation, headless.

The camera is given by ``T_world_camera`` in our optical convention (+z forward, +x right, +y down) and
pinhole intrinsics (default: the D435 colour camera at 640x480, FACTS.md section 4); MuJoCo's cameras look
along -z with +y up, so the pose is turned by diag(1, -1, -1) at the boundary. Depth is metres along +z;
0 = no surface. The D435 noise model is switchable: stereo RMS z^2 * 0.08 / (fx * 0.05), 1 mm quantisation,
invalid pixels where the depth jumps (occlusion edges). Set ``MUJOCO_GL=egl`` on a GPU, ``osmesa`` on a CPU.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from .cell import Cell

D435_COLOUR = dict(width=640, height=480, fx=616.4, fy=616.2, cx=310.3, cy=236.6)
OPTICAL_TO_MUJOCO = np.diag([1.0, -1.0, -1.0])


@dataclasses.dataclass(frozen=True)
class Intrinsics:
    width: int = D435_COLOUR["width"]
    height: int = D435_COLOUR["height"]
    fx: float = D435_COLOUR["fx"]
    fy: float = D435_COLOUR["fy"]
    cx: float = D435_COLOUR["cx"]
    cy: float = D435_COLOUR["cy"]

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])


@dataclasses.dataclass
class RGBD:
    """rgb (H, W, 3) uint8; depth (H, W) float32 m; segmentation (H, W) int: object index, -1 elsewhere."""

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray
    K: np.ndarray
    T_world_camera: np.ndarray


def _set_camera(cell: Cell, T_world_camera: np.ndarray, intr: Intrinsics) -> int:
    m = cell.model
    cam = m.camera("sensor").id
    R = T_world_camera[:3, :3] @ OPTICAL_TO_MUJOCO
    mujoco.mju_mat2Quat(quat := np.zeros(4), R.reshape(-1))
    m.cam_pos[cam], m.cam_quat[cam] = T_world_camera[:3, 3], quat
    m.cam_resolution[cam] = (intr.width, intr.height)
    m.cam_intrinsic[cam] = _intrinsic_lengths(intr)
    m.cam_sensorsize[cam] = (intr.width * 1e-3, intr.height * 1e-3)  # 1 mm "pixels": lengths = pixels / 1000
    return cam


def _intrinsic_lengths(intr: Intrinsics) -> np.ndarray:
    """MuJoCo's (focal x, focal y, principal x, principal y) in sensor lengths (pixel = 1e-3 here). Measured
    against projected meshes: MuJoCo's principal point is the sensor centre minus the image's, and its pixel
    (u, v) is centred at (u + 0.5, v + 0.5); we want Open3D's convention (pixel u at x = (u - cx) z / fx),
    hence the half-pixel shift."""
    cx, cy = intr.cx + 0.5, intr.cy + 0.5
    return np.array([intr.fx, intr.fy, intr.width / 2 - cx, intr.height / 2 - cy]) * 1e-3


def look_at(eye, target) -> np.ndarray:
    """T_world_camera (optical frame: +z forward, +y down) at ``eye`` looking at ``target``, x horizontal."""
    z = np.subtract(target, eye) / np.linalg.norm(np.subtract(target, eye))
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = eye
    return T


def orbit(target, azimuth: float, elevation: float, distance: float) -> np.ndarray:
    """``look_at`` from ``distance`` m away at ``azimuth`` rad (about world z, from +x) and ``elevation`` rad
    (above the horizontal) around ``target``."""
    direction = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                          np.sin(elevation)])
    return look_at(np.asarray(target) + distance * direction, target)


def render(cell: Cell, T_world_camera, intrinsics: Intrinsics | None = None, noise: bool = False,
           rng: np.random.Generator | None = None) -> RGBD:
    """Render colour, depth and segmentation from ``T_world_camera (4, 4)`` (optical frame, metres)."""
    intr = intrinsics or Intrinsics()
    T = np.asarray(T_world_camera, np.float64)
    cam = _set_camera(cell, T, intr)
    mujoco.mj_forward(cell.model, cell.data)
    with mujoco.Renderer(cell.model, intr.height, intr.width) as renderer:
        renderer.update_scene(cell.data, cam)
        rgb = renderer.render().copy()
        renderer.enable_depth_rendering()
        depth = renderer.render().astype(np.float32)
        renderer.disable_depth_rendering()
        renderer.enable_segmentation_rendering()
        ids = renderer.render()[..., 0]
    far = cell.model.vis.map.zfar * cell.model.stat.extent
    depth[depth >= 0.99 * far] = 0.0
    geom_body = cell.model.geom_bodyid
    object_of_body = np.full(cell.model.nbody, -1)
    object_of_body[cell.object_bodies] = np.arange(len(cell.object_bodies))
    segmentation = np.where(ids >= 0, object_of_body[geom_body[np.maximum(ids, 0)]], -1)
    if noise:
        depth = d435_noise(depth, intr.fx, rng or np.random.default_rng(0))
    return RGBD(rgb, depth, segmentation, intr.K, T)


def d435_noise(depth: np.ndarray, fx: float, rng: np.random.Generator, edge_jump: float = 0.02) -> np.ndarray:
    """FACTS.md section 4: stereo noise RMS z^2 * 0.08 / (fx * 0.050), 1 mm quantisation, and invalid (0)
    pixels where the depth jumps by more than ``edge_jump`` m to a neighbour (occlusion edges)."""
    z = depth.astype(np.float64)
    noisy = np.where(z > 0, z + rng.normal(size=z.shape) * z**2 * 0.08 / (fx * 0.050), 0.0)
    noisy = np.round(noisy * 1000.0) / 1000.0
    jump = np.zeros(z.shape, bool)
    across, down = np.abs(np.diff(z, axis=1)) > edge_jump, np.abs(np.diff(z, axis=0)) > edge_jump
    jump[:, 1:] |= across
    jump[:, :-1] |= across  # both sides of the edge
    jump[1:, :] |= down
    jump[:-1, :] |= down
    noisy[jump] = 0.0
    return noisy.astype(np.float32)
