"""The paper's 13 stages on real RGB-D data: ``inputs``, ``perception`` (1, 4-8), ``filters`` (10-11),
``motion`` (12-13), and ``runner`` (``run``: all of them in order, the ``PlanResult``).

Attributes load on first use, so that reading and checking input files (``inputs``) imports no JAX."""

import importlib

_WHERE = {"load_observation": "inputs", "PlanResult": "runner", "RobotState": "perception",
          "object_cloud": "perception", "run": "runner", "scene_cloud": "perception"}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'selgrasp.pipeline' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    globals()[name] = value  # once
    return value
