"""Built-in grippers, from primitive boxes with the dimensions of ../shared/FACTS.md (approximate where
marked there). All in the grasp frame: origin at the mount face, +z approach, +x closing.

Robotiq 2F-140 (the default):
- coupling 13.9 mm behind the mount face; body 0.085 (x) x 0.075 (y) x 0.090 (z);
- per side, a linkage envelope covering the knuckles and the parallel 4-bar links over the whole stroke
  (they sweep it while closing): x from 0.020 to 0.101 (knuckles stick out past the pads), z 0.055-0.135;
- fingers: pad 0.0075 (x) x 0.030 (y) x 0.070 (z) with its inner face on the closing plane, backed by the
  distal finger plate. The pads move on an arc of radius R = 0.1 m: inner face at x = w / 2 and the pad
  centre at z = 0.201 - R (1 - cos(asin(w / 2R))), so they rise as they close (0.172 m open, 0.201 closed).
"""

from __future__ import annotations

import functools

import numpy as np
import trimesh

from ..names import GRIPPER_NAMES
from .gripper import GripperModel


def _box(x0, x1, y0, y1, z0, z1) -> trimesh.Trimesh:
    """An axis-aligned box from its extents, metres."""
    box = trimesh.creation.box(extents=(x1 - x0, y1 - y0, z1 - z0))
    box.apply_translation(((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2))
    return box


def _robotiq(name, stroke, link_radius, pad_z_closed, body, envelope, pad, plate_drop, tcp_depth):
    """A Robotiq 2F gripper: parallel 4-bar fingers on an arc of ``link_radius`` (see the module doc)."""
    bx, by, bz, coupling = body
    env_x1, env_z0, env_z1, env_y = envelope
    pad_t, pad_w, pad_l = pad
    fixed = [
        _box(-0.038, 0.038, -0.038, 0.038, -coupling, 0.0),  # flange coupling (a square stand-in for the disc)
        _box(-bx / 2, bx / 2, -by / 2, by / 2, 0.0, bz),
        _box(0.020, env_x1, -env_y, env_y, env_z0, env_z1),
        _box(-env_x1, -0.020, -env_y, env_y, env_z0, env_z1),
    ]
    finger = [
        _box(0.0, pad_t, -pad_w / 2, pad_w / 2, -pad_l / 2, pad_l / 2),  # pad, centred on the finger origin
        _box(pad_t, pad_t + 0.015, -0.9 * pad_w / 2, 0.9 * pad_w / 2, -plate_drop, pad_l / 2 + 0.002),
    ]

    def finger_offset(w):
        w = np.asarray(w, dtype=np.float64)
        theta = np.arcsin(np.clip(w / (2 * link_radius), 0.0, 1.0))
        z = pad_z_closed - link_radius * (1 - np.cos(theta))
        return np.stack([w / 2, np.zeros_like(w), z], axis=-1)

    return GripperModel.from_parts(fixed, finger, finger_offset, stroke, tcp_depth, name=name)


def robotiq_2f140() -> GripperModel:
    # tcp_depth: pad centre at full opening (0.172 m); the pads rise to 0.201 m when closed
    return _robotiq("robotiq_2f140", stroke=0.140, link_radius=0.100, pad_z_closed=0.201,
                    body=(0.085, 0.075, 0.090, 0.0139), envelope=(0.101, 0.055, 0.135, 0.020),
                    pad=(0.0075, 0.030, 0.070), plate_drop=0.065, tcp_depth=0.172)


def robotiq_2f85() -> GripperModel:
    """Robotiq 2F-85 (approx.): stroke 85 mm, same linkage family with 57 mm links and shorter pads."""
    return _robotiq("robotiq_2f85", stroke=0.085, link_radius=0.057, pad_z_closed=0.145,
                    body=(0.080, 0.065, 0.070, 0.010), envelope=(0.065, 0.045, 0.100, 0.017),
                    pad=(0.0065, 0.022, 0.038), plate_drop=0.045, tcp_depth=0.132)


def franka_panda() -> GripperModel:
    """Franka Emika hand (approx.): 0.20 x 0.06 hand body, 20 x 54 mm fingers sliding straight along x,
    stroke 80 mm, grasp centre 0.1034 m from the mount face."""
    body = _box(-0.100, 0.100, -0.030, 0.030, 0.0, 0.0584)
    finger = _box(0.0, 0.012, -0.010, 0.010, -0.027, 0.027)  # centred on z = 0.0854 by the offset

    def finger_offset(w):
        w = np.asarray(w, dtype=np.float64)
        return np.stack([w / 2, np.zeros_like(w), np.full_like(w, 0.0584 + 0.027)], axis=-1)

    return GripperModel.from_parts(body, finger, finger_offset, 0.080, 0.1034, name="franka_panda",
                                   voxel_size=0.0015)


GRIPPERS = {name: globals()[name] for name in GRIPPER_NAMES}  # each built by the function of its name


@functools.cache
def load_gripper(name: str = "robotiq_2f140") -> GripperModel:
    """A built-in gripper by name: ``"robotiq_2f140"`` (default), ``"robotiq_2f85"`` or ``"franka_panda"``; or
    a gripper file (``.yaml``, ``.yml`` or ``.json``: ``selgrasp.robot.gripper_file``). One shared (immutable)
    instance per name, so its SDF grids are built once per process."""
    if name in GRIPPERS:
        return GRIPPERS[name]()
    if str(name).lower().endswith((".yaml", ".yml", ".json")):
        from .gripper_file import load_gripper_file

        return load_gripper_file(name)
    raise ValueError(f"gripper: expected one of {sorted(GRIPPERS)} or a gripper file (.yaml, .yml, .json), "
                     f"got {name!r}")
