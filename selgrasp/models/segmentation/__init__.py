"""Stage 3, segmentation: instance masks in the RGB-D image, and choosing the target among them.

``GeometricSegmenter`` is weight-free (support planes removed, the rest split at depth jumps), for scenes with
unknown objects; ``maskrcnn`` (the torch extra) the trained model for the six printed objects;
``select_instance`` picks the instance at (or nearest) a pixel, ``select_by_name`` the one of a class;
``select_at_pixel`` segments and selects at a pixel, refusing selections that cannot be one object.
"""

from .geometric import GeometricConfig, GeometricSegmenter
from .protocol import Instances, Segmenter, select_by_name, select_instance
from .selection import Selection, select_at_pixel

__all__ = ["GeometricConfig", "GeometricSegmenter", "Instances", "Segmenter", "Selection", "select_at_pixel",
           "select_by_name", "select_instance"]
