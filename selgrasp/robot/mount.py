"""Hand-eye mount: where the gripper and the wrist camera sit on the UR5 flange.

    T_base_camera = fk(q) @ T_flange_gripper @ T_gripper_camera
    T_base_grasp  = T_base_camera @ T_camera_grasp                 (paper stage 12)
    T_base_flange = T_base_grasp @ inv(T_flange_gripper)           (what ik solves for)

Frames: flange = UR5 DH frame 6 (z out of the flange); gripper = our grasp frame at the gripper base (+z
approach, +x closing); camera = the optical frame (+z forward, +x right, +y down in the image), metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..transforms import check_rigid_poses, invert_rigid

COUPLING_2F140 = 0.0139  # m, Robotiq flange coupling (FACTS.md section 2)


def _translation(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _default_gripper() -> np.ndarray:
    return _translation(0.0, 0.0, COUPLING_2F140)


def _default_camera() -> np.ndarray:
    # D435 on the coupling, 7.5 cm off the closing plane on the -y side, looking along the approach, turned
    # by pi about its axis (image up = towards the fingers' plane); its image x runs along the closing axis,
    # so both fingers stay out of the middle of the view. (approx.)
    T = _translation(0.0, -0.075, 0.02)
    T[:2, :2] = [[-1.0, 0.0], [0.0, -1.0]]
    return T


@dataclass(frozen=True)
class HandEyeMount:
    """``T_flange_gripper`` and ``T_gripper_camera`` as (4, 4) rigid transforms, metres."""

    T_flange_gripper: np.ndarray = field(default_factory=_default_gripper)
    T_gripper_camera: np.ndarray = field(default_factory=_default_camera)

    def __post_init__(self):
        for name in ("T_flange_gripper", "T_gripper_camera"):
            value = np.asarray(getattr(self, name))
            if value.shape != (4, 4):
                raise ValueError(f"{name}: expected shape (4, 4), got {value.shape}")
            object.__setattr__(self, name, check_rigid_poses(value[None], name)[0])

    @property
    def T_flange_camera(self) -> np.ndarray:
        return self.T_flange_gripper @ self.T_gripper_camera

    @property
    def T_camera_gripper(self) -> np.ndarray:
        """The current gripper pose seen from the wrist camera: fixed, whatever the arm does."""
        return invert_rigid(self.T_gripper_camera)

