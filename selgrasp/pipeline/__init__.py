"""The paper's 13 stages on real RGB-D data: inputs, perception, generation, filters, robot."""

from .inputs import load_observation
from .pipeline import PlanResult, RobotState, object_cloud, run, scene_cloud

__all__ = ["PlanResult", "RobotState", "load_observation", "object_cloud", "run", "scene_cloud"]
