"""selgrasp: selective 6-DoF grasping in cluttered workspaces.

Grasp frame everywhere: origin at the gripper base (mount face), +z approach, +x closing axis; metres.

The names below are imported on first use (``import selgrasp`` loads neither JAX nor Warp, so the CLI starts
at once); importing selgrasp turns JAX's persistent compilation cache on (``selgrasp.cache``).
"""

import importlib

from .cache import enable_jax_cache

enable_jax_cache()

_WHERE = {  # public name -> "module" (the same name there), "module:name", or "module:" (the module)
    "available_backends": "backend",
    "PipelineConfig": "config",
    "check_collisions": "kernels.collision",
    "collision_mask": "kernels.collision",
    "gripper_grids": "kernels.collision",
    "jax_warp_kernels": "kernels.collision",
    "penetration_cost": "kernels.collision",
    "PointCloud": "kernels.point_cloud",
    "warp_gripper": "kernels.collision",
    "PlanResult": "pipeline",
    "RobotState": "pipeline",
    "load_observation": "pipeline",
    "plan": "pipeline:run",
    "Planner": "planner",
    "ur5": "robot.ur5:",
    "GripperModel": "robot.gripper",
    "load_gripper": "robot.grippers",
    "HandEyeMount": "robot.mount",
    "Grasps": "types",
    "GripperSDF": "types",
    "Observation": "types",
    "SDFGrid": "types",
}
__all__ = sorted(_WHERE)
__version__ = "0.1.0"


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'selgrasp' has no attribute {name!r}")
    module_name, colon, attribute = _WHERE[name].partition(":")
    module = importlib.import_module(f".{module_name}", __name__)
    value = module if colon and not attribute else getattr(module, attribute or name)
    globals()[name] = value  # once
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
