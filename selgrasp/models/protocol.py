"""The interface every grasp generator (the weight-free antipodal sampler, the learned model) offers."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import jax

from ..types import Grasps


@runtime_checkable
class GraspGenerator(Protocol):
    """``generator(key, points, valid, normals, support_normal) -> Grasps`` of a fixed size.

    key:     a ``jax.random`` key; the same key and cloud give the same grasps
    points:  ``(N, 3)`` object cloud in the camera frame (camera at the origin), metres
    valid:   ``(N,)`` bool
    normals: ``(N, 3)`` unit outward normals, (0, 0, 0) where unknown, or None; a generator may ignore them
    support_normal: ``(3,)`` unit up-normal of the surface the object rests on (camera frame), or None; a
             generator may ignore it
    Returns ``Grasps`` with poses ``T_camera_grasp``.
    """

    def __call__(self, key: jax.Array, points: jax.Array, valid: jax.Array,
                 normals: jax.Array | None = None, support_normal: jax.Array | None = None) -> Grasps: ...


def scene_arguments(generator, scene_points, support_plane=None) -> dict:
    """The keyword arguments ``generator`` takes beside the object's cloud: ``scene_points (M, 3)`` (camera
    frame, m) and, when given, ``support_plane (4,)``, for a generator whose ``wants_scene`` is true (the
    learned one refines against them or sees them); nothing for the others or without ``scene_points``."""
    if scene_points is None or not getattr(generator, "wants_scene", False):
        return {}
    return {"scene_points": scene_points, **({} if support_plane is None else {"support_plane": support_plane})}
