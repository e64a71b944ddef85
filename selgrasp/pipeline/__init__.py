"""The paper's 13 stages on real RGB-D data: inputs, perception, generation, filters, robot.

Attributes load on first use, so that reading and checking input files (``inputs``) imports no JAX."""

import importlib

_WHERE = {"load_observation": "inputs", "PlanResult": "pipeline", "RobotState": "pipeline",
          "object_cloud": "pipeline", "run": "pipeline", "scene_cloud": "pipeline"}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'selgrasp.pipeline' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    globals()[name] = value  # once
    return value
