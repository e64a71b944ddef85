"""Grasp generators (and, later, segmenters). A generator is anything matching ``GraspGenerator``."""

from .antipodal import AntipodalConfig, AntipodalGenerator
from .protocol import GraspGenerator

__all__ = ["AntipodalConfig", "AntipodalGenerator", "GraspGenerator"]
