"""A pinhole RGB-D camera in the MuJoCo cell: colour, metric depth and per-object segmentation, headless.

The camera is given by ``T_world_camera`` in our optical convention (+z forward, +x right, +y down) and
pinhole intrinsics (default: the D435 colour camera at 640x480, FACTS.md section 4); MuJoCo's cameras look
along -z with +y up, so the pose is turned by diag(1, -1, -1) at the boundary. Depth is metres along +z;
0 = no surface. The D435 noise model is switchable: stereo RMS z^2 * 0.08 / (fx * 0.05), 1 mm quantisation,
invalid pixels where the depth jumps (occlusion edges); ``DepthNoise`` adds flying pixels, holes and ripple.
Set ``MUJOCO_GL=egl`` on a GPU, ``osmesa`` on a CPU.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
from scipy import ndimage

from ..transforms import quaternion_wxyz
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
    m.cam_pos[cam], m.cam_quat[cam] = T_world_camera[:3, 3], quaternion_wxyz(R)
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


def render(cell: Cell, T_world_camera, intrinsics: Intrinsics | None = None, noise: bool | DepthNoise = False,
           rng: np.random.Generator | None = None) -> RGBD:
    """Render colour, depth and segmentation from ``T_world_camera (4, 4)`` (optical frame, metres); ``noise``:
    the D435's (``d435_noise``; True: ``DepthNoise()``, its edges dropped), drawn from ``rng``."""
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
    if noise is not False:
        depth = d435_noise(depth, intr.fx, rng or np.random.default_rng(0), None if noise is True else noise)
    return RGBD(rgb, depth, segmentation, intr.K, T)


@dataclasses.dataclass(frozen=True)
class DepthNoise:
    """A D435's depth beyond the stereo RMS and 1 mm quantisation (FACTS.md section 4), for renders that look like
    real frames. edge: what happens where the depth jumps by more than edge_jump m to a neighbour (occlusion
    edges): "drop" (invalid, 0: the SDK's default) or "fly" (flying pixels: the depth anywhere between the near
    and the far surface, over edge_width pixels: what a hole-filled or smoothed stream gives); holes: the share
    of the image lost in invalid blobs of hole_radius pixels (specular, dark or thin surfaces the matcher
    misses); ripple: m at 1 m (growing with z^2), the standard deviation of an error correlated over
    ripple_length pixels (the matcher's ripple on smooth surfaces)."""

    edge: str = "drop"
    edge_jump: float = 0.02
    edge_width: int = 1
    holes: float = 0.0
    hole_radius: float = 4.0
    ripple: float = 0.0
    ripple_length: float = 6.0

    def __post_init__(self):
        if self.edge not in ("drop", "fly"):
            raise ValueError(f"edge: expected 'drop' or 'fly', got {self.edge!r}")
        if not (self.edge_jump > 0 and self.edge_width >= 1 and self.hole_radius > 0 and self.ripple_length > 0):
            raise ValueError(f"edge_jump, hole_radius, ripple_length: expected > 0 and edge_width >= 1, got "
                             f"{self.edge_jump}, {self.hole_radius}, {self.ripple_length}, {self.edge_width}")
        if not (0 <= self.holes < 1 and self.ripple >= 0):
            raise ValueError(f"holes: expected in [0, 1), ripple >= 0, got {self.holes}, {self.ripple}")

    @classmethod
    def random(cls, rng: np.random.Generator) -> DepthNoise:
        """One draw of the variety real frames show: edges dropped or flying (1-3 px) alike, up to 3 % of the
        image in holes, a ripple of up to 2 mm at 1 m."""
        fly = bool(rng.random() < 0.5)
        return cls(edge="fly" if fly else "drop", edge_width=int(rng.integers(1, 4)) if fly else 1,
                   holes=float(rng.uniform(0.0, 0.03)), hole_radius=float(rng.uniform(2.0, 8.0)),
                   ripple=float(rng.uniform(0.0, 0.002)))


def d435_noise(depth: np.ndarray, fx: float, rng: np.random.Generator, noise: DepthNoise | None = None) -> np.ndarray:
    """``depth (H, W)`` m (0: no surface) as a D435 measures it: stereo noise RMS z^2 * 0.08 / (fx * 0.050), 1 mm
    quantisation, and what ``noise`` (default ``DepthNoise()``: occlusion edges dropped) adds."""
    noise = noise or DepthNoise()
    z = depth.astype(np.float64)
    noisy = np.where(z > 0, z + rng.normal(size=z.shape) * z**2 * 0.08 / (fx * 0.050), 0.0)
    if noise.ripple:
        smooth = ndimage.gaussian_filter(rng.normal(size=z.shape), noise.ripple_length)
        noisy = np.where(z > 0, noisy + noise.ripple * z**2 * smooth / max(float(smooth.std()), 1e-12), 0.0)
    jump = np.zeros(z.shape, bool)
    across, down = np.abs(np.diff(z, axis=1)) > noise.edge_jump, np.abs(np.diff(z, axis=0)) > noise.edge_jump
    jump[:, 1:] |= across
    jump[:, :-1] |= across  # both sides of the edge
    jump[1:, :] |= down
    jump[:-1, :] |= down
    if noise.edge_width > 1:
        jump = ndimage.binary_dilation(jump, iterations=noise.edge_width - 1)
    if noise.edge == "drop":
        noisy[jump] = 0.0
    else:  # anywhere between the nearest and the farthest surface around
        size = 2 * noise.edge_width + 1
        near = ndimage.minimum_filter(np.where(z > 0, z, np.inf), size)
        far = ndimage.maximum_filter(z, size)
        seen = np.isfinite(near)  # some surface around
        near = np.where(seen, near, far)
        flying = near + rng.uniform(size=z.shape) * (far - near)
        noisy = np.where(jump & seen, flying, noisy)
    noisy = np.round(noisy * 1000.0) / 1000.0  # 1 mm steps
    if noise.holes:
        seeds = rng.random(z.shape) < noise.holes / (np.pi * noise.hole_radius**2)
        noisy[ndimage.distance_transform_edt(~seeds) <= noise.hole_radius] = 0.0
    return noisy.astype(np.float32)
