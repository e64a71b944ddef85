"""selgrasp: selective 6-DoF grasping in cluttered workspaces.

Grasp frame everywhere: origin at the gripper base (mount face), +z approach, +x closing axis; metres.
"""

from .backend import available_backends
from .config import PipelineConfig
from .kernels.collision import check_collisions, jax_warp_kernels, penetration_cost, warp_gripper
from .pipeline import PlanResult, RobotState, load_observation
from .pipeline import run as plan
from .robot import ur5
from .robot.gripper import GripperModel
from .robot.grippers import load_gripper
from .robot.mount import HandEyeMount
from .types import Grasps, GripperSDF, Observation, SDFGrid

__all__ = [
    "Grasps",
    "GripperModel",
    "GripperSDF",
    "HandEyeMount",
    "Observation",
    "PipelineConfig",
    "PlanResult",
    "RobotState",
    "SDFGrid",
    "available_backends",
    "check_collisions",
    "jax_warp_kernels",
    "load_gripper",
    "load_observation",
    "penetration_cost",
    "plan",
    "ur5",
    "warp_gripper",
]
__version__ = "0.1.0"
