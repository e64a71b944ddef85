"""Simulated data for the pipeline: a ray-cast synthetic tabletop (``synthetic``) and the MuJoCo printer cell."""

import importlib.util
import os

# With MUJOCO_GL=osmesa, importing triton (torchvision's detection models pull it in) after MuJoCo has loaded
# libOSMesa crashes the process (two LLVMs); loaded the other way round both work. So when triton is installed
# (with torch), it is imported (0.5 s) before any simulator module can import MuJoCo.
if os.environ.get("MUJOCO_GL") == "osmesa" and importlib.util.find_spec("triton") is not None:
    import triton  # noqa: F401
