"""selgrasp: selective 6-DoF grasping in cluttered workspaces.

Grasp frame everywhere: origin at the gripper base (mount face), +z approach, +x closing axis; metres.
"""

from .backend import available_backends
from .kernels.collision import check_collisions, jax_warp_kernels, penetration_cost, warp_gripper
from .robot.gripper import GripperModel
from .robot.grippers import load_gripper
from .types import GripperSDF, SDFGrid

__all__ = [
    "GripperModel",
    "GripperSDF",
    "SDFGrid",
    "available_backends",
    "check_collisions",
    "jax_warp_kernels",
    "load_gripper",
    "penetration_cost",
    "warp_gripper",
]
__version__ = "0.1.0"
