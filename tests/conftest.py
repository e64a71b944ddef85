"""Shared fixtures. Tests run on the CPU; tests marked ``gpu`` are skipped where Warp sees no CUDA device."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

# SDF grids and JAX's compiled programs go to a cache of this run (unless $SELGRASP_CACHE_DIR names one), never
# the user's; set before selgrasp is imported, which points JAX's persistent cache there (selgrasp.cache).
if not os.environ.get("SELGRASP_CACHE_DIR"):
    os.environ["SELGRASP_CACHE_DIR"] = tempfile.mkdtemp(prefix="selgrasp-tests-")
    atexit.register(shutil.rmtree, os.environ["SELGRASP_CACHE_DIR"], True)

import selgrasp  # noqa: E402
import selgrasp.sim  # noqa: E402, F401  before any test imports MuJoCo (triton first: see selgrasp/sim/__init__.py)


def _cuda_available() -> bool:
    if "warp" not in selgrasp.available_backends():
        return False
    from selgrasp.backend import warp_device

    return warp_device().startswith("cuda")


def pytest_collection_modifyitems(config, items):
    if any("gpu" in item.keywords for item in items) and not _cuda_available():
        skip = pytest.mark.skip(reason="needs a CUDA GPU visible to warp-lang (none on this machine)")
        for item in items:
            if "gpu" in item.keywords:
                item.add_marker(skip)


BACKENDS = selgrasp.available_backends()


def random_poses(rng: np.random.Generator, g: int, spread: float = 0.15) -> np.ndarray:
    """``(g, 4, 4)`` random rigid poses with translations in a cube of half-size ``spread`` metres."""
    poses = np.tile(np.eye(4), (g, 1, 1))
    poses[:, :3, :3] = Rotation.random(g, random_state=int(rng.integers(1 << 31))).as_matrix()
    poses[:, :3, 3] = rng.uniform(-spread, spread, (g, 3))
    return poses


def poses_placing_point_at(q_grasp: np.ndarray, rotations: np.ndarray | None = None) -> np.ndarray:
    """Poses ``T_world_grasp (M, 4, 4)`` that put the world origin at grasp-frame points ``q_grasp (M, 3)``."""
    m = len(q_grasp)
    R = np.tile(np.eye(3), (m, 1, 1)) if rotations is None else rotations
    poses = np.tile(np.eye(4), (m, 1, 1))
    poses[:, :3, :3] = R
    poses[:, :3, 3] = -np.einsum("mij,mj->mi", R, q_grasp)  # p_world = R q + t = 0
    return poses
