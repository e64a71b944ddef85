"""Simulated data for the pipeline: a ray-cast synthetic tabletop (``synthetic``) and the MuJoCo printer cell.

Rendering is headless: where ``MUJOCO_GL`` is unset, it is chosen here, before any simulator module imports
MuJoCo: ``egl`` where an NVIDIA GPU is present, else ``osmesa`` (software; Debian's ``libosmesa6``).
"""

import importlib.util
import os
from pathlib import Path


def headless_gl() -> str:
    """The ``MUJOCO_GL`` to use when none is set: ``"egl"`` with an NVIDIA device, else ``"osmesa"``."""
    return "egl" if Path("/dev/nvidia0").exists() else "osmesa"


os.environ.setdefault("MUJOCO_GL", headless_gl())

# With MUJOCO_GL=osmesa, importing triton (torchvision's detection models pull it in) after MuJoCo has loaded
# libOSMesa crashes the process (two LLVMs); loaded the other way round both work. So when triton is installed
# (with torch), it is imported (0.5 s) before any simulator module can import MuJoCo.
if os.environ.get("MUJOCO_GL") == "osmesa" and importlib.util.find_spec("triton") is not None:
    import triton  # noqa: F401
