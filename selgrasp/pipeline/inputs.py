"""Observations from files, checked (paper stages 2-3 as a user's data arrives).

    colour: PNG / JPG, 8-bit RGB (grey or RGBA are converted)
    depth:  PNG uint16 (metres = value / depth_scale; the D435 default is 1000) or .npy float metres
            (depth_scale must then be 1)
    intrinsics: JSON, one of {"K": 3x3}, {"fx", "fy", "cx", "cy"} or Open3D's {"width", "height",
            "intrinsic_matrix": 9 numbers, column-major}
    mask:   PNG, nonzero = target
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
from PIL import Image

from ..types import Observation

log = logging.getLogger("selgrasp")
PLAUSIBLE_DEPTH = (0.1, 5.0)  # m, median valid depth outside this warns that depth_scale may be wrong


def _file(path, what: str) -> Path:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what}: file not found: {path}")
    return path


def load_rgb(path) -> np.ndarray:
    path = _file(path, "rgb")
    image = Image.open(path)
    if image.mode not in ("RGB", "RGBA", "L", "P"):
        raise ValueError(f"rgb: {path} has mode {image.mode}; expected an 8-bit RGB, RGBA or grey image")
    return np.asarray(image.convert("RGB"))


def load_depth(path, depth_scale: float) -> np.ndarray:
    """Depth in metres ``(H, W)`` float32 from a uint16 PNG (value / depth_scale) or a float .npy."""
    path = _file(path, "depth")
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise ValueError(f"depth_scale: expected a positive number (units per metre), got {depth_scale}")
    if path.suffix.lower() == ".npy":
        raw = np.load(path)
        if raw.ndim != 2 or not np.issubdtype(raw.dtype, np.floating):
            raise ValueError(f"depth: {path} must hold an (H, W) float array in metres, got {raw.dtype} {raw.shape}")
        if depth_scale != 1.0:
            raise ValueError(f"depth_scale: a float .npy depth ({path}) is in metres; expected 1, got {depth_scale}")
        depth = raw.astype(np.float32)
    else:
        raw = np.asarray(Image.open(path))
        if raw.ndim != 2 or raw.dtype not in (np.uint16, np.int32, np.uint8):
            raise ValueError(f"depth: {path} must be a single-channel 16-bit PNG, got {raw.dtype} {raw.shape}")
        if raw.dtype == np.uint8:
            raise ValueError(f"depth: {path} is 8-bit; depth needs 16 bits (uint16 PNG) or a float .npy")
        depth = raw.astype(np.float32) / np.float32(depth_scale)
    depth[~np.isfinite(depth)] = 0.0
    if np.any(depth < 0):
        raise ValueError(f"depth: {path} has negative values (min {depth.min()})")
    valid = depth[depth > 0]
    if valid.size == 0:
        raise ValueError(f"depth: {path} has no valid (nonzero) pixel")
    median = float(np.median(valid))
    if not PLAUSIBLE_DEPTH[0] <= median <= PLAUSIBLE_DEPTH[1]:
        log.warning("depth: median depth of %s is %.3f m with depth_scale %g, outside %.1f-%.1f m: is the "
                    "depth scale right? (RealSense default: 1000 units per metre)", path, median, depth_scale,
                    *PLAUSIBLE_DEPTH)
    return depth


def load_intrinsics(path, size: tuple[int, int]) -> np.ndarray:
    """``(3, 3)`` K from JSON (see the module docstring), checked against the image ``size = (H, W)``."""
    path = _file(path, "intrinsics")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"intrinsics: {path} is not valid JSON ({err})") from None
    if isinstance(data, dict) and "K" in data:
        K = np.asarray(data["K"], dtype=np.float64)
    elif isinstance(data, dict) and "intrinsic_matrix" in data:
        K = np.asarray(data["intrinsic_matrix"], dtype=np.float64).reshape(3, 3).T  # Open3D: column-major
    elif isinstance(data, dict) and {"fx", "fy", "cx", "cy"} <= set(data):
        K = np.array([[data["fx"], 0, data["cx"]], [0, data["fy"], data["cy"]], [0, 0, 1]], dtype=np.float64)
    else:
        raise ValueError(f'intrinsics: {path} must hold "K" (3x3), "fx"/"fy"/"cx"/"cy" or Open3D\'s '
                         f'"intrinsic_matrix"; found keys {sorted(data) if isinstance(data, dict) else data!r}')
    return check_intrinsics(K, size, str(path))


def check_intrinsics(K, size: tuple[int, int], where: str = "K") -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    H, W = size
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ValueError(f"intrinsics: {where} must give a finite 3x3 matrix, got shape {K.shape}")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if not (np.allclose(K[2], [0, 0, 1]) and K[1, 0] == 0 and K[0, 1] == 0):
        raise ValueError(f"intrinsics: {where} must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    if not (0 <= cx <= W and 0 <= cy <= H):
        raise ValueError(f"intrinsics: {where} principal point ({cx}, {cy}) lies outside the {W}x{H} image")
    if not (0.2 * W <= fx <= 10 * W and 0.2 * W <= fy <= 10 * W):
        raise ValueError(f"intrinsics: {where} focal lengths fx = {fx}, fy = {fy} px are implausible for a {W}x{H} "
                         f"image (expected {0.2 * W:.0f}-{10 * W:.0f} px); intrinsics of another resolution?")
    return K


def load_mask(path, depth: np.ndarray) -> np.ndarray:
    path = _file(path, "mask")
    mask = np.asarray(Image.open(path))
    if mask.ndim == 3:
        mask = mask.max(axis=-1)
    mask = mask != 0
    if mask.shape != depth.shape:
        raise ValueError(f"mask: {path} is {mask.shape[1]}x{mask.shape[0]}, the depth is "
                         f"{depth.shape[1]}x{depth.shape[0]}")
    if not mask.any():
        raise ValueError(f"mask: {path} is empty (no nonzero pixel)")
    covered = int(np.count_nonzero(depth[mask] > 0))
    if covered == 0:
        raise ValueError(f"mask: none of the {int(mask.sum())} pixels of {path} has valid depth")
    return mask


def load_observation(rgb, depth, intrinsics, depth_scale: float, mask=None) -> Observation:
    """An ``Observation`` from file paths, every check applied (errors name the file and the value)."""
    colour = load_rgb(rgb)
    metres = load_depth(depth, depth_scale)
    if colour.shape[:2] != metres.shape:
        raise ValueError(f"rgb / depth: sizes differ: {rgb} is {colour.shape[1]}x{colour.shape[0]}, {depth} is "
                         f"{metres.shape[1]}x{metres.shape[0]} (register depth to colour first)")
    K = load_intrinsics(intrinsics, metres.shape)
    target = None if mask is None else load_mask(mask, metres)
    return Observation(colour, metres, K.astype(np.float32), target)
