"""Grasp generators (and, later, segmenters). A generator is anything matching ``GraspGenerator``."""

from .antipodal import AntipodalConfig, AntipodalGenerator
from .protocol import GraspGenerator


def generator_name(config, support_known: bool) -> str:
    """The generator ``config.grasp_generator`` stands for: "auto" is "graspnet" when the support's up-normal is
    known (``support_known``), else "antipodal"."""
    if config.grasp_generator == "auto":
        return "graspnet" if support_known else "antipodal"
    return config.grasp_generator


def make_generator(config, gripper) -> GraspGenerator:
    """Stage 9's generator named by ``config.grasp_generator`` (a ``PipelineConfig``; "auto" resolved with
    ``generator_name`` first) for ``gripper``; the learned one (``graspnet``, its weights from
    ``config.graspnet.weights`` or the bundled ones) is imported only when asked for."""
    if config.grasp_generator == "auto":
        raise ValueError('config.grasp_generator: "auto" depends on the scene: resolve it with generator_name')
    if config.grasp_generator == "graspnet":
        from .graspnet import GraspNetGenerator

        return GraspNetGenerator(gripper, config.graspnet)
    return AntipodalGenerator(gripper, config.generator)


__all__ = ["AntipodalConfig", "AntipodalGenerator", "GraspGenerator", "generator_name", "make_generator"]
