"""What the benchmark scripts share: the device a run is on, named for its table and its files.

The scripts run as ``python benchmarks/NAME.py`` (this folder is then first on ``sys.path``), so they import
this module and each other by name.
"""

from __future__ import annotations

import os
import platform

import selgrasp


def warp_cuda() -> bool:
    """Whether Warp is installed and sees a CUDA device."""
    if "warp" not in selgrasp.available_backends():
        return False
    from selgrasp.backend import warp_device

    return warp_device().startswith("cuda")


def device_label() -> tuple[str, str]:
    """(name, file label) of the GPU Warp or JAX runs on, else of the CPU: ("NVIDIA H100 80GB HBM3",
    "nvidia-h100-80gb-hbm3") or ("AMD EPYC ..., 2 cores", "cpu-2core")."""
    import jax

    name = None
    if warp_cuda():
        import warp as wp

        name = wp.get_device("cuda:0").name
    elif jax.default_backend() == "gpu":
        name = jax.devices()[0].device_kind
    if name:
        return name, "".join(c if c.isalnum() else "-" for c in name.lower()).strip("-")
    model = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")),
                 platform.processor())
    cores = len(os.sched_getaffinity(0))
    return f"{model}, {cores} cores", f"cpu-{cores}core"
