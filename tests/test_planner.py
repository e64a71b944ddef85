"""``selgrasp.Planner``: warm once, then other frames of the same size compile nothing (counted with
``jax.monitoring``'s compile events), real frames included where ``../shared/real`` is present."""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np
import pytest
from PIL import Image

import selgrasp
from selgrasp.pipeline import RobotState, load_observation
from selgrasp.planner import example_observation
from selgrasp.sim.synthetic import render

ROOT = Path(__file__).resolve().parents[1]
FRAMES = ROOT.parent / "shared" / "real" / "tabletop"
MASKS = ROOT / "benchmarks" / "real_tabletop" / "masks"
COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"  # one per XLA compile (or persistent-cache read)
_compiles: list[str] = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, seconds, **kwargs: _compiles.append(event) if event == COMPILE_EVENT else None)


def _compiles_during(fn) -> tuple[int, object]:
    before = len(_compiles)
    out = fn()
    return len(_compiles) - before, out


def _real_frame(name: str, index: int):
    observation = load_observation(FRAMES / f"{name}-color.png", FRAMES / f"{name}-depth.png",
                                   FRAMES / "intrinsics.json", 1000.0)
    return observation._replace(mask=np.asarray(Image.open(MASKS / f"{name}.png")) == index)


@pytest.fixture(scope="module")
def planner():
    return selgrasp.Planner(image_size=(640, 480))


def test_a_warm_planner_compiles_nothing_for_other_frames(planner):
    assert planner.warmup_s > 0 and len(_compiles) > 0
    scene = render(seed=3)  # another noise draw; the box instead of the warm-up's cylinder
    box = selgrasp.Observation(scene["rgb"], scene["depth"], scene["K"].astype(np.float32), scene["masks"]["box"])
    frames = [("box, no robot pose", box, None), ("box, joints", box, RobotState(joints=scene["joints"]))]
    if FRAMES.is_dir():  # a mug, and a white bowl whose sampler grasps all fail (the learned fallback runs)
        frames += [("real 000000 mug", _real_frame("000000", 1), None),
                   ("real 000003 bowl", _real_frame("000003", 10), None)]
    for name, observation, state in frames:
        count, result = _compiles_during(lambda o=observation, s=state: planner.plan(o, s))
        assert count == 0, f"{name}: {count} compiles after the warm-up"
        assert result.counts["candidates"] > 0


def test_example_observation_is_resampled_with_its_intrinsics():
    full, joints = example_observation((640, 480))
    half, _ = example_observation((320, 240))
    assert half.depth.shape == (240, 320) and half.mask.shape == (240, 320) and joints.shape == (6,)
    np.testing.assert_allclose(half.K[0, 0], full.K[0, 0] / 2, rtol=1e-6)
    # a pixel's ray is the same at both sizes: the centre of half-size pixel (u, v) is full-size (2u+0.5, 2v+0.5)
    u, v = 100, 80
    ray_half = np.linalg.solve(half.K.astype(np.float64), [u, v, 1.0])
    ray_full = np.linalg.solve(full.K.astype(np.float64), [2 * u + 0.5, 2 * v + 0.5, 1.0])
    np.testing.assert_allclose(ray_half, ray_full, atol=1e-6)
    assert half.depth[v, u] == full.depth[2 * v + 1, 2 * u + 1]  # the nearer of the two full-size pixels


def test_planner_arguments_are_checked():
    with pytest.raises(ValueError, match="image_size"):
        selgrasp.Planner(image_size=(640,), warm=False)
    with pytest.raises(ValueError, match="gripper"):
        selgrasp.Planner(gripper="no_such_hand", warm=False)
