"""One plan's inputs from files, as ``selgrasp plan`` and ``selgrasp serve`` both take them: the config, the
observation (with the target's mask) and the robot state, checked, every error a ``ValueError`` or
``FileNotFoundError`` whose message names the argument (the CLI prints it after ``selgrasp:``, the server
answers it with a 400)."""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .config import PipelineConfig, check_margins
from .pipeline.inputs import load_observation
from .types import Observation

if TYPE_CHECKING:
    from .pipeline import RobotState


def plan_inputs(args, config: PipelineConfig | None = None) -> tuple[PipelineConfig, Observation, RobotState]:
    """``(config, observation, robot_state)`` from ``args``, which holds ``selgrasp plan``'s arguments by their
    names (``rgb``, ``depth``, ``depth_scale``, ``intrinsics``: paths and a number; one of ``mask`` (a path),
    ``target_pixel`` ("u,v") or ``target`` (a class name, with ``segmenter_weights``); ``joints`` or
    ``camera_pose`` (JSON paths) or neither; ``plane``, ``seed``, ``gripper``, ``backend``, ``generator`` and
    ``config`` (a YAML path), each None to keep the config's; ``force``, if present: an implausible depth scale
    only warns). ``config``: the base, instead of ``args.config`` or the default."""
    if config is None:
        config = PipelineConfig.from_yaml(args.config) if args.config else PipelineConfig()
    collision = dataclasses.replace(config.collision, backend=args.backend or config.collision.backend)
    config = dataclasses.replace(config, seed=config.seed if args.seed is None else args.seed,
                                 gripper=args.gripper or config.gripper, collision=collision,
                                 grasp_generator=args.generator or config.grasp_generator)
    if args.plane is not None:
        config = with_plane(config, args.plane)
    observation = load_observation(args.rgb, args.depth, args.intrinsics, args.depth_scale, args.mask,
                                   force=getattr(args, "force", False))
    joints = None if args.joints is None else json_array(args.joints, "--joints", "q", (6,))
    pose = None if args.camera_pose is None else json_array(args.camera_pose, "--camera-pose", "T_base_camera", (4, 4))
    from .robot.grippers import load_gripper

    gripper = load_gripper(config.gripper)  # a gripper file's errors before any work
    check_margins(config, gripper.band)
    from .pipeline import RobotState  # everything is checked: now the modules that work on it (JAX)

    if args.target_pixel is not None:
        observation = observation._replace(mask=mask_at_pixel(observation, args.target_pixel, gripper.max_width))
    if args.target is not None:
        observation = observation._replace(mask=mask_of_class(observation, args.target, args.segmenter_weights))
    return config, observation, RobotState(joints=joints, T_base_camera=pose)


def read_json(path: str, what: str):
    """What the JSON file ``path`` holds; an error naming ``what`` when it is missing or not JSON."""
    file = Path(path)
    if not file.is_file():
        raise FileNotFoundError(f"{what} file not found: {path}")
    try:
        return json.loads(file.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{what} {path} is not valid JSON ({err})") from None


def json_array(path: str, what: str, key: str, shape: tuple) -> np.ndarray:
    """``shape`` array from a JSON file holding it bare or under ``key``."""
    data = read_json(path, what)
    try:
        value = np.asarray(data[key] if isinstance(data, dict) and key in data else data, dtype=np.float64)
    except (TypeError, ValueError):
        value = np.zeros(0)
    if value.shape != shape:
        raise ValueError(f"{what} {path}: expected {shape} numbers (bare or under {key!r}), got shape {value.shape}")
    return value


def with_plane(config: PipelineConfig, text: str) -> PipelineConfig:
    """``config`` with the support plane ``--plane`` names: auto, none or a JSON file."""
    if text in ("auto", "none"):
        collision = dataclasses.replace(config.collision, plane=None)
        support = dataclasses.replace(config.support, estimate=text == "auto")
        return dataclasses.replace(config, collision=collision, support=support)
    if not Path(text).is_file():
        raise ValueError(f"--plane: expected auto, none or a JSON file, got {text!r} (no such file)")
    file, data = text, read_json(text, "--plane")
    values, frame = (data.get("plane"), data.get("frame", "camera")) if isinstance(data, dict) else (data, "camera")
    plane = np.asarray(values, dtype=np.float64) if values is not None else np.zeros(0)
    if plane.shape != (4,) or not np.all(np.isfinite(plane)):
        raise ValueError(f"--plane: {file} must hold four numbers (a, b, c, d), bare or under 'plane'; "
                         f"got {values!r}")
    norm = float(np.linalg.norm(plane[:3]))
    if not norm > 0:
        raise ValueError(f"--plane: {file}: the normal (a, b, c) is zero")
    collision = dataclasses.replace(config.collision, plane=tuple(float(v) for v in plane / norm), plane_frame=frame)
    return dataclasses.replace(config, collision=collision)


def mask_at_pixel(observation: Observation, text: str, max_width: float) -> np.ndarray:
    """The object at (or nearest) the pixel ``text`` = "u,v" (``models.segmentation.select_at_pixel``)."""
    from .models.segmentation import select_at_pixel

    try:
        u, v = (float(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"--target-pixel: expected u,v (two numbers, pixels), got {text!r}") from None
    selection = select_at_pixel(observation, (u, v), max_width=max_width)
    print(f"selgrasp plan: {len(selection.instances.masks)} objects off the support plane; the one at ({u:g}, {v:g}) "
          f"has {int(selection.mask.sum())} pixels and spans {selection.extent:.3f} m", file=sys.stderr)
    for warning in selection.warnings:
        print(f"selgrasp plan: WARNING: {warning}", file=sys.stderr)
    return selection.mask


def mask_of_class(observation: Observation, name: str, weights) -> np.ndarray:
    """The trained segmenter's one instance of the class ``name`` (``weights``: default the bundled ones)."""
    try:
        from .models.segmentation import maskrcnn
    except ImportError as err:
        raise ValueError(f"--target needs the torch extra (pip install 'selgrasp[torch]'): {err}") from None
    if name not in maskrcnn.CLASSES:  # before loading any weights
        raise ValueError(f"--target: expected one of {list(maskrcnn.CLASSES)}, got {name!r}")
    return _segmenter(None if weights is None else str(weights)).find(observation.rgb, name)


@functools.lru_cache(maxsize=2)
def _segmenter(weights: str | None):
    """The Mask R-CNN segmenter with ``weights``, loaded once per process (a server's requests share it)."""
    from .models.segmentation import maskrcnn

    return maskrcnn.MaskRCNNSegmenter(maskrcnn.load_weights(weights))
