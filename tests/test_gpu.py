"""CUDA paths at sizes a CPU test would not afford (run on a GPU machine; skipped elsewhere)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import random_poses

import selgrasp
from selgrasp.kernels._collision_numpy import point_distances

pytestmark = pytest.mark.gpu


def test_warp_and_jax_on_cuda_match_the_oracle():
    from selgrasp.backend import warp_device

    assert warp_device().startswith("cuda")
    rng = np.random.default_rng(5)
    gripper = selgrasp.load_gripper()
    poses = random_poses(rng, 1000, spread=0.3)
    points = rng.uniform(-1.5, 1.5, (20_000, 3))  # sparse enough that about half the grasps are free
    widths = rng.uniform(0, gripper.max_width, 1000)
    d_min = np.concatenate([point_distances(gripper.sdf(), poses[i:i + 100], widths[i:i + 100], points).min(axis=1)
                            for i in range(0, 1000, 100)])
    want = d_min < 0
    sure = np.abs(d_min) > 1e-4
    assert 0.1 < want.mean() < 0.9
    for backend in ("warp", "jax"):
        got = selgrasp.check_collisions(poses, points, gripper, widths, backend=backend)
        np.testing.assert_array_equal(got[sure], want[sure])
    f = jax.jit(selgrasp.jax_warp_kernels(gripper)[0])
    args = [jnp.asarray(a, jnp.float32) for a in (poses, widths, points)]
    got = f(*args, jnp.ones(len(points), bool))
    np.testing.assert_array_equal(np.asarray(got)[sure], want[sure])
    assert jax.devices()[0].platform == "gpu"
    from selgrasp.kernels.collision import _warp_in_jax

    assert _warp_in_jax()  # so collision_mask ran the Warp tiles inside jax.jit
    got = jax.jit(selgrasp.collision_mask)(selgrasp.gripper_grids(gripper), *args)
    np.testing.assert_array_equal(np.asarray(got)[sure], want[sure])


def test_small_numpy_kinematics_run_on_the_cpu_beside_a_gpu(monkeypatch):
    from selgrasp.robot import ur5

    devices = []

    def spied(q):
        out = fk_kernel(q)
        devices.append(next(iter(out[0].devices())).platform)
        return out

    fk_kernel = ur5._fk
    monkeypatch.setattr(ur5, "_fk", spied)
    q = np.random.default_rng(0).uniform(-3, 3, (ur5.HOST_ROWS + 1, 6))
    few, many = ur5.fk(q[:5]), ur5.fk(q)
    assert devices == ["cpu", "gpu"]
    np.testing.assert_allclose(few, many[:5], atol=1e-5)
