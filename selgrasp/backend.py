"""Backend resolution: the one place that looks at devices and optional imports.

``backend`` is ``"auto" | "jax" | "warp" | "numpy"``, resolved once, outside any jit:
the argument, else the ``SELGRASP_BACKEND`` environment variable, else auto. Auto picks Warp when
warp-lang is installed (its culled, early-exit kernel is the fastest path on CUDA *and* on the CPU,
see benchmarks/pages/collision.md), else JAX. NumPy (the float64 oracle) is never picked automatically.
"""

from __future__ import annotations

import functools
import importlib.util
import os

BACKENDS = ("jax", "warp", "numpy")


@functools.cache
def warp_installed() -> bool:
    return importlib.util.find_spec("warp") is not None


@functools.cache
def warp_device() -> str:
    """``"cuda:0"`` when Warp sees a CUDA device, else ``"cpu"`` (initialises Warp; imports it lazily)."""
    import warp as wp

    wp.config.quiet = True  # no banner at init
    wp.config.log_level = wp.LOG_WARNING  # no "Module ... load" lines on every first launch
    wp.init()
    return "cuda:0" if wp.is_cuda_available() else "cpu"


def package_versions() -> dict:
    """Python and the installed versions of selgrasp and the packages its results depend on (metadata only:
    nothing is imported)."""
    import importlib.metadata as md
    import platform

    versions = {"python": platform.python_version()}
    for package in ("selgrasp", "jax", "jaxlib", "warp-lang", "numpy", "open3d", "trimesh", "mujoco", "ray"):
        try:
            versions[package] = md.version(package)
        except md.PackageNotFoundError:
            pass
    return versions


def available_backends() -> list[str]:
    """Names of the collision backends usable in this environment, fastest first."""
    return (["warp"] if warp_installed() else []) + ["jax", "numpy"]


def resolve_backend(backend: str = "auto") -> str:
    """Turn ``backend`` (or ``$SELGRASP_BACKEND`` when it is ``"auto"``) into a concrete backend name."""
    if backend == "auto":
        backend = os.environ.get("SELGRASP_BACKEND", "auto")
    if backend == "auto":
        return "warp" if warp_installed() else "jax"
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of 'auto', {', '.join(map(repr, BACKENDS))}; got {backend!r}")
    if backend == "warp" and not warp_installed():
        raise ImportError("backend='warp' needs warp-lang: pip install 'selgrasp[warp]'")
    return backend
