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
PLAUSIBLE_DEPTH = (0.1, 5.0)  # m, a median valid depth outside this: depth_scale is wrong (unless forced)
CENTRE_SHIFT = 0.2  # the principal point lies at most this share of the image's side from its centre


def _file(path, what: str) -> Path:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what}: file not found: {path}")
    return path


def _image(path, what: str) -> Image.Image:
    """The decoded image at ``path``; an error naming ``what`` when the file is missing, empty, truncated or
    not an image."""
    path = _file(path, what)
    try:
        image = Image.open(path)
        image.load()  # PIL decodes lazily: a truncated file fails here, not later
    except (OSError, ValueError, SyntaxError) as err:  # UnidentifiedImageError is an OSError
        raise ValueError(f"{what}: cannot decode {path} as an image ({err})") from None
    return image


def load_rgb(path) -> np.ndarray:
    image = _image(path, "rgb")
    if image.mode not in ("RGB", "RGBA", "L", "P"):
        raise ValueError(f"rgb: {path} has mode {image.mode}; expected an 8-bit RGB, RGBA or grey image")
    return np.asarray(image.convert("RGB"))


def load_depth(path, depth_scale: float, force: bool = False) -> np.ndarray:
    """Depth in metres ``(H, W)`` float32 from a uint16 PNG (value / depth_scale) or a float .npy. A median
    depth outside ``PLAUSIBLE_DEPTH`` (a wrong ``depth_scale``, mm read as m) is an error unless ``force``."""
    path = _file(path, "depth")
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise ValueError(f"depth_scale: expected a positive number (units per metre), got {depth_scale}")
    if path.suffix.lower() == ".npy":
        try:
            raw = np.load(path)
        except (OSError, ValueError, EOFError) as err:
            raise ValueError(f"depth: cannot read {path} as a NumPy .npy array ({err})") from None
        if raw.ndim != 2 or not np.issubdtype(raw.dtype, np.floating):
            raise ValueError(f"depth: {path} must hold an (H, W) float array in metres, got {raw.dtype} {raw.shape}")
        if depth_scale != 1.0:
            raise ValueError(f"depth_scale: a float .npy depth ({path}) is in metres; expected 1, got {depth_scale}")
        depth = raw.astype(np.float32)
    else:
        raw = np.asarray(_image(path, "depth"))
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
        message = (f"depth: the median depth of {path} is {median:.3f} m with depth_scale {depth_scale:g}, outside "
                   f"{PLAUSIBLE_DEPTH[0]:g}-{PLAUSIBLE_DEPTH[1]:g} m: is the depth scale right? (RealSense default: "
                   "1000 units per metre)")
        if not force:
            raise ValueError(message + "; --force to plan anyway")
        log.warning(message)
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
    if {"width", "height"} <= set(data) and (data["height"], data["width"]) != tuple(size):
        raise ValueError(f"intrinsics: {path} is for a {data['width']}x{data['height']} image, the images are "
                         f"{size[1]}x{size[0]}")
    return check_intrinsics(K, size, str(path))


def check_intrinsics(K, size: tuple[int, int], where: str = "K") -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    H, W = size
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ValueError(f"intrinsics: {where} must give a finite 3x3 matrix, got shape {K.shape}")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if not (np.allclose(K[2], [0, 0, 1]) and K[1, 0] == 0 and K[0, 1] == 0):
        raise ValueError(f"intrinsics: {where} must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    if not (abs(cx - W / 2) <= CENTRE_SHIFT * W and abs(cy - H / 2) <= CENTRE_SHIFT * H):
        raise ValueError(f"intrinsics: {where} principal point ({cx}, {cy}) lies more than {CENTRE_SHIFT:.0%} of the "
                         f"{W}x{H} image from its centre; intrinsics of another resolution?")
    if not (0.2 * W <= fx <= 10 * W and 0.2 * W <= fy <= 10 * W):
        raise ValueError(f"intrinsics: {where} focal lengths fx = {fx}, fy = {fy} px are implausible for a {W}x{H} "
                         f"image (expected {0.2 * W:.0f}-{10 * W:.0f} px); intrinsics of another resolution?")
    return K


def load_mask(path, depth: np.ndarray) -> np.ndarray:
    mask = np.asarray(_image(path, "mask"))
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


def load_observation(rgb, depth, intrinsics, depth_scale: float, mask=None, force: bool = False) -> Observation:
    """An ``Observation`` from file paths, every check applied (errors name the file and the value;
    ``force``: an implausible depth scale only warns)."""
    colour = load_rgb(rgb)
    metres = load_depth(depth, depth_scale, force)
    if colour.shape[:2] != metres.shape:
        raise ValueError(f"rgb / depth: sizes differ: {rgb} is {colour.shape[1]}x{colour.shape[0]}, {depth} is "
                         f"{metres.shape[1]}x{metres.shape[0]} (register depth to colour first)")
    K = load_intrinsics(intrinsics, metres.shape)
    target = None if mask is None else load_mask(mask, metres)
    return Observation(colour, metres, K.astype(np.float32), target)
