"""The learned 6-DOF grasp generator (6-DOF GraspNet style): PointNet++ encoder, conditional VAE, evaluator,
refinement against the scene; ``train`` fits it to simulator-labelled grasps."""

from .generator import GraspNetGenerator, sample_grasps
from .model import GraspNet, ModelConfig
from .weights import bundled_weights, load_weights, save_weights

__all__ = ["GraspNet", "GraspNetGenerator", "ModelConfig", "bundled_weights", "load_weights", "sample_grasps",
           "save_weights"]
