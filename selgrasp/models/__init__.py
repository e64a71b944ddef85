"""Grasp generators (and, later, segmenters). A generator is anything matching ``GraspGenerator``."""

from .antipodal import AntipodalConfig, AntipodalGenerator
from .protocol import GraspGenerator


def make_generator(config, gripper) -> GraspGenerator:
    """Stage 9's generator named by ``config.grasp_generator`` (a ``PipelineConfig``) for ``gripper``; the
    learned one (``graspnet``, its weights from ``config.graspnet.weights`` or the bundled ones) is imported
    only when asked for."""
    if config.grasp_generator == "graspnet":
        from .graspnet import GraspNetGenerator

        return GraspNetGenerator(gripper, config.graspnet)
    return AntipodalGenerator(gripper, config.generator)


__all__ = ["AntipodalConfig", "AntipodalGenerator", "GraspGenerator", "make_generator"]
