"""The collision check over several devices (``check_collisions(..., devices=...)``): the verdicts of one device,
the grasps split, or the points past a device's share, on four CPU devices that XLA makes for a child process
(``--xla_force_host_platform_device_count=4``: this process's JAX is already started with one)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import selgrasp

CHILD = r"""
import json, sys
import numpy as np
import jax
import selgrasp
sys.path.insert(0, sys.argv[1])
from conftest import random_poses

rng = np.random.default_rng(7)
gripper = selgrasp.load_gripper()
points = rng.uniform(-0.05, 0.05, (4000, 3))  # a 10 cm object among grasps 50 cm apart
poses, widths = random_poses(rng, 2100, spread=0.25), rng.uniform(0.0, gripper.max_width, 2100)
one = selgrasp.check_collisions(poses, points, gripper, widths, 0.003, "jax")
cloud = selgrasp.PointCloud(points)
out = {"devices": len(jax.devices()), "colliding": float(one.mean())}
for name, devices in [("all", "all"), ("two", 2), ("list", jax.devices()[1:4])]:
    out[name] = bool(np.array_equal(selgrasp.check_collisions(poses, cloud, gripper, widths, 0.003, "jax",
                                                              devices=devices), one))
from selgrasp.kernels import _collision_sharded
_collision_sharded.POINTS_PER_DEVICE = 1000  # this cloud now counts as too large: the points are split instead
out["points_split"] = bool(np.array_equal(selgrasp.check_collisions(poses, points, gripper, widths, 0.003, "jax",
                                                                    devices="all"), one))
_collision_sharded.POINTS_PER_DEVICE = 1 << 23
out["few"] = bool(np.array_equal(selgrasp.check_collisions(poses[:3], points, gripper, widths[:3], 0.003, "jax",
                                                           devices="all"), one[:3]))  # fewer grasps than devices
if "warp" in selgrasp.available_backends():
    out["warp"] = bool(np.array_equal(selgrasp.check_collisions(poses, points, gripper, widths, 0.003, "warp",
                                                                devices="all"), one))
print(json.dumps(out))
"""


def test_four_devices_give_the_verdicts_of_one():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    run = subprocess.run([sys.executable, "-c", CHILD, os.path.dirname(__file__)], capture_output=True, text=True,
                         env=env, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["devices"] == 4 and 0.1 < out["colliding"] < 0.9  # a mix, so that equal verdicts say something
    assert out["all"] and out["two"] and out["list"] and out["few"] and out["points_split"]
    assert out.get("warp", True)


def test_bad_devices_are_named():
    gripper, poses, points = selgrasp.load_gripper(), np.tile(np.eye(4), (2, 1, 1)), np.zeros((3, 3))
    with pytest.raises(ValueError, match="devices: expected 'all', a count or a list of jax devices"):
        selgrasp.check_collisions(poses, points, gripper, backend="jax", devices="gpu")
    with pytest.raises(ValueError, match=r"devices: expected 1\.\.1"):
        selgrasp.check_collisions(poses, points, gripper, backend="jax", devices=5)
    with pytest.raises(ValueError, match="devices: the numpy backend runs on the host alone"):
        selgrasp.check_collisions(poses, points, gripper, backend="numpy", devices="all")
