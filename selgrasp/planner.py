"""A warm planner: ``Planner(config, gripper, image_size)`` compiles the pipeline once, then plans many frames.

JAX compiles each jitted stage the first time it sees a shape (seconds per stage on a CPU); later frames of
the same image size reuse it (the clouds and candidate sets are padded to fixed buckets). ``warmup`` plans the
bundled example scene, resampled to ``image_size``, with every stage-9 generator the config can choose (a
pair's first alone and both together, so its fallback is compiled too), with and without a robot pose, and the
arm's kernels for every batch size stage 13 may use. With JAX's persistent cache (``selgrasp.cache``) a second
process's warm-up reads the compiled programs back.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path

import numpy as np

from .config import PipelineConfig, check_margins
from .models import make_generator
from .pipeline import PlanResult, RobotState, load_observation, run
from .robot import ur5
from .robot.grippers import load_gripper
from .types import Observation

AUTO_CHOICES = ("antipodal+graspnet", "graspnet+antipodal")  # what "auto" resolves to with a support normal


class Planner:
    """Plans grasps with one configuration, compiled once.

    config: a ``PipelineConfig`` (default ``PipelineConfig()``); gripper: a built-in gripper's name or a
    gripper file (``selgrasp.robot.gripper_file``) in place of ``config.gripper``; image_size: ``(W, H)``
    pixels of the frames to come (others work, and compile on first sight); warm: compile now (``warmup``).
    """

    def __init__(self, config: PipelineConfig | None = None, gripper: str | None = None,
                 image_size: tuple[int, int] = (640, 480), warm: bool = True):
        config = config or PipelineConfig()
        self.config = config if gripper is None else dataclasses.replace(config, gripper=str(gripper))
        self.gripper = load_gripper(self.config.gripper)  # a gripper file's errors now
        check_margins(self.config, self.gripper.band)
        size = tuple(image_size)
        if len(size) != 2 or not all(isinstance(n, int | np.integer) and 16 <= n <= 8192 for n in size):
            raise ValueError(f"image_size: expected (width, height) in pixels, 16-8192 each, got {image_size!r}")
        self.image_size = (int(size[0]), int(size[1]))
        self.warmup_s: float | None = None
        if warm:
            self.warmup()

    def plan(self, observation: Observation, robot_state: RobotState | None = None, *,
             config: PipelineConfig | None = None, progress: Callable[[str], None] | None = None,
             known_obstacles: np.ndarray | None = None) -> PlanResult:
        """``selgrasp.pipeline.run`` with this planner's config (or ``config``, e.g. one request's overrides);
        the arguments and the result are ``run``'s."""
        return run(observation, config or self.config, robot_state, progress=progress,
                   known_obstacles=known_obstacles)

    def warmup(self) -> float:
        """Compile every stage for ``image_size`` (see the module docstring). Returns the seconds it took."""
        start = time.perf_counter()
        observation, joints = example_observation(self.image_size)
        name = self.config.grasp_generator
        pair = AUTO_CHOICES[0] if name == "auto" else name if "+" in name else None  # either order: same shapes
        for single in pair.split("+") if pair else (name,):
            generator = make_generator(dataclasses.replace(self.config, grasp_generator=single), self.gripper)
            run(observation, self.config, RobotState(joints=joints), generator=generator)
        if pair:  # its fallback: both generators' candidates at once
            generator = make_generator(dataclasses.replace(self.config, grasp_generator=pair), self.gripper)
            run(observation, self.config, RobotState(joints=joints), generator=generator.both())
        run(observation, self.config)  # no robot pose: the support estimated (or none), no IK
        ur5.warm_up(self.config.generator.num_candidates + self.config.graspnet.num_candidates)  # a pair's G
        self.warmup_s = time.perf_counter() - start
        return self.warmup_s


def example_observation(image_size: tuple[int, int] = (640, 480)) -> tuple[Observation, np.ndarray]:
    """The bundled example scene (a cylinder and a box on a table, 640x480, the cylinder masked) resampled to
    ``image_size = (W, H)`` (``resampled``), and the UR5 joints (6,) rad it was seen from."""
    path = Path(str(resources.files("selgrasp") / "assets" / "example"))
    obs = load_observation(path / "rgb.png", path / "depth.png", path / "intrinsics.json", 1000.0, path / "mask.png")
    joints = np.asarray(json.loads((path / "joints.json").read_text())["q"], np.float64)
    return resampled(obs, image_size), joints


def resampled(obs: Observation, image_size: tuple[int, int]) -> Observation:
    """``obs`` at ``image_size = (W, H)``: every image by its nearest pixel, the intrinsics scaled with it (a
    pixel's ray stays the ray through the same point of the scene)."""
    height, width = obs.depth.shape
    new_width, new_height = image_size
    if (new_width, new_height) == (width, height):
        return obs
    sx, sy = new_width / width, new_height / height
    rows = np.minimum(((np.arange(new_height) + 0.5) / sy).astype(int), height - 1)
    cols = np.minimum(((np.arange(new_width) + 0.5) / sx).astype(int), width - 1)
    K = np.array(obs.K, np.float64)
    K[0, 0], K[0, 2] = K[0, 0] * sx, (K[0, 2] + 0.5) * sx - 0.5
    K[1, 1], K[1, 2] = K[1, 1] * sy, (K[1, 2] + 0.5) * sy - 0.5
    pick = np.ix_(rows, cols)
    mask = None if obs.mask is None else obs.mask[pick]
    return Observation(obs.rgb[pick], obs.depth[pick], K.astype(obs.K.dtype), mask)
