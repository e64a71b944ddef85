"""Training and held-out objects from an installed mesh package: the 1 000 ``random_urdfs`` objects of
``pybullet_data`` (pip ``pybullet``, the ``meshes`` extra; zlib licence). Each is a union of 1-104 convex
pieces, already decomposed as a physics engine needs (every piece is its own convex hull), so MuJoCo collides it
as drawn: the pieces become the ``SimObject``'s parts (k-means merged to at most ``MAX_PARTS``).

Objects 0-999 are split by index: those with ``index % 10 == 9`` are held out (``library_object(...,
held_out=True)``, for ``eval-generator``), the rest train. The largest extent is drawn from ``size_range``,
the object turned at random and set to rest on z = 0, mass PLA x fill, as the procedural objects are.

    obj = library_object(np.random.default_rng(7))          # a SimObject named mesh_<index>
"""

from __future__ import annotations

import functools
import importlib.util
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from .objects import FILL_FRACTION, MAX_PARTS, PLA_DENSITY, SimObject, merge_parts
from .procedural import LIBRARY_KIND

LIBRARY_SIZE = 1000
HELD_OUT_EVERY = 10  # index % 10 == 9: held out


def library_root() -> Path:
    """The ``random_urdfs`` folder of the installed ``pybullet_data``; an error naming the extra without it."""
    spec = importlib.util.find_spec("pybullet_data")
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError("kinds: 'mesh' needs pybullet_data (pip install pybullet, the 'meshes' extra)")
    root = Path(next(iter(spec.submodule_search_locations))) / "random_urdfs"
    if not root.is_dir():
        raise FileNotFoundError(f"kinds: 'mesh' needs {root} (a pybullet_data without its random_urdfs)")
    return root


def library_indices(held_out: bool) -> np.ndarray:
    """The objects' indices of one split (``held_out``: every tenth, from 9)."""
    index = np.arange(LIBRARY_SIZE)
    return index[(index % HELD_OUT_EVERY == HELD_OUT_EVERY - 1) == held_out]


@functools.lru_cache(maxsize=64)
def library_pieces(index: int) -> tuple[np.ndarray, ...]:
    """Object ``index``'s convex pieces as stored (the OBJ's connected bodies), one ``(V_k, 3)`` array each, in
    the package's units."""
    if not 0 <= index < LIBRARY_SIZE:
        raise ValueError(f"index: expected 0..{LIBRARY_SIZE - 1}, got {index}")
    path = library_root() / f"{index:03d}" / f"{index:03d}.obj"
    mesh = trimesh.load(path, force="mesh", process=False)
    pieces = tuple(np.asarray(body.vertices, np.float64) for body in mesh.split(only_watertight=False)
                   if len(body.vertices) >= 4)
    if not pieces:
        raise ValueError(f"objects: {path} holds no piece of 4 or more vertices")
    return pieces


def library_object(rng: np.random.Generator, size_range=(0.03, 0.12), held_out: bool = False,
                   index: int | None = None, name: str | None = None) -> SimObject:
    """A library object (drawn from the split ``held_out`` names, or object ``index``) scaled so its largest
    extent is drawn uniformly from ``size_range`` (m), turned at random and resting on z = 0; ``name`` defaults
    to ``mesh_<index>``."""
    if not 0 < size_range[0] <= size_range[1]:
        raise ValueError(f"size_range: expected 0 < low <= high (m), got {size_range}")
    if index is None:
        split = library_indices(held_out)
        index = int(split[rng.integers(len(split))])
    pieces = merge_parts(library_pieces(index), MAX_PARTS)
    points = np.concatenate(pieces)
    scale = rng.uniform(*size_range) / np.ptp(points, axis=0).max()
    R = Rotation.random(random_state=rng).as_matrix()
    centre = (points.min(0) + points.max(0)) / 2
    parts = [(p - centre) * scale @ R.T for p in pieces]
    low = min(p[:, 2].min() for p in parts)
    hulls = [trimesh.convex.convex_hull(p - [0.0, 0.0, low]) for p in parts]
    mass = sum(h.volume for h in hulls) * PLA_DENSITY * FILL_FRACTION
    return SimObject(name or f"{LIBRARY_KIND}_{index:03d}", trimesh.util.concatenate(hulls),
                     tuple(np.asarray(h.vertices, np.float32) for h in hulls), float(mass))
