"""Grasp generators (``antipodal``, ``graspnet``, two of them ``combined``; anything matching ``GraspGenerator``)
and segmenters (``segmentation``: the geometric one and Mask R-CNN)."""

import dataclasses

from .antipodal import AntipodalConfig, AntipodalGenerator
from .protocol import GraspGenerator


def generator_name(config, support: str | None) -> str:
    """The generator ``config.grasp_generator`` stands for. "auto", by what is known of the support's up-normal
    (``support``): "given" (a ``collision.plane`` or a robot pose: the printer cell) -> "graspnet+antipodal";
    "estimated" (only a plane fitted to the scene: real tables) -> "antipodal+graspnet"; None -> "antipodal"
    (the learned generator needs the normal). Each was measured better where it is used (``PipelineConfig``)."""
    if support not in ("given", "estimated", None):
        raise ValueError(f"support: expected 'given', 'estimated' or None, got {support!r}")
    if config.grasp_generator == "auto":
        return {"given": "graspnet+antipodal", "estimated": "antipodal+graspnet", None: "antipodal"}[support]
    return config.grasp_generator


def make_generator(config, gripper) -> GraspGenerator:
    """Stage 9's generator named by ``config.grasp_generator`` (a ``PipelineConfig``; "auto" resolved with
    ``generator_name`` first) for ``gripper``; the learned one (``graspnet``, its weights from
    ``config.graspnet.weights`` or the bundled ones) is imported only when asked for."""
    if config.grasp_generator == "auto":
        raise ValueError('config.grasp_generator: "auto" depends on the scene: resolve it with generator_name')
    if "+" in config.grasp_generator:  # both, the first's verified grasps tried first (models.combined)
        from .combined import CombinedGenerator, Deferred

        first, second = (dataclasses.replace(config, grasp_generator=name)
                         for name in config.grasp_generator.split("+"))
        return CombinedGenerator(make_generator(first, gripper), Deferred(lambda: make_generator(second, gripper)))
    if config.grasp_generator == "graspnet":
        from .graspnet import GraspNetGenerator

        return GraspNetGenerator(gripper, config.graspnet)
    return AntipodalGenerator(gripper, config.generator)


__all__ = ["AntipodalConfig", "AntipodalGenerator", "GraspGenerator", "generator_name", "make_generator"]
