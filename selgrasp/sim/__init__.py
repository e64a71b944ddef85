"""Simulated data for the pipeline: a ray-cast synthetic tabletop (``synthetic``) and the MuJoCo printer cell."""

import importlib.util
import os

# With MUJOCO_GL=osmesa, importing triton (torchvision's detection models pull it in) after MuJoCo has loaded
# libOSMesa crashes the process (two LLVMs); loaded the other way round both work. So when torchvision is
# installed, its detection models are imported before any simulator module can import MuJoCo.
if os.environ.get("MUJOCO_GL") == "osmesa" and importlib.util.find_spec("torchvision") is not None:
    import torchvision.models.detection  # noqa: F401
