"""Objects for the cell: the six Dex-Net 2.0 "adversarial" test objects of the paper, or any ``SimObject``
(a mesh with its convex parts and mass; ``selgrasp.sim.procedural`` makes training objects).

Meshes (metres, z up, resting on z = 0) are copied from the project's shared data into
``selgrasp/assets/objects``. MuJoCo collides a mesh as its convex hull, so each object is decomposed into
convex parts with CoACD (threshold 0.08, at most 32 parts; FACTS.md section 5). The decomposition takes
6-80 s per object, so it ships with the package (``<name>.parts.npz``, hull vertices only) and is rebuilt with
``python -m selgrasp.sim.objects``. MuJoCo caps every hull at 64 vertices (the MJX limit) when compiling.
"""

from __future__ import annotations

import dataclasses
import functools
from importlib import resources
from pathlib import Path

import numpy as np
import trimesh
from scipy.cluster.vq import kmeans2

from ..names import OBJECT_NAMES

OBJECTS = OBJECT_NAMES
PLA_DENSITY = 1240.0  # kg/m^3
FILL_FRACTION = 0.4  # printed parts weigh 30-50 % of solid PLA (FACTS.md section 5)
COACD_THRESHOLD = 0.08
MAX_PARTS = 32


@dataclasses.dataclass(frozen=True, eq=False)
class SimObject:
    """A rigid object for the cell. name: label (the bundled names, or any other); mesh: metres, in the frame
    the object is placed "as printed" (resting on z = 0, placed turned about z only); parts: convex parts that
    collide, one ``(V_k, 3)`` array of vertices each (their hulls are used); mass: kg."""

    name: str
    mesh: trimesh.Trimesh
    parts: tuple[np.ndarray, ...]
    mass: float

    def __post_init__(self):
        if not self.parts or any(np.ndim(p) != 2 or np.shape(p)[1] != 3 or len(p) < 4 for p in self.parts):
            raise ValueError(f"parts: expected (V_k >= 4, 3) vertex arrays, got shapes "
                             f"{[np.shape(p) for p in self.parts]}")
        if not self.mass > 0:
            raise ValueError(f"mass: expected > 0 kg, got {self.mass}")

    def merged(self, count: int) -> SimObject:
        """The same object with at most ``count`` convex parts (``merge_parts``)."""
        return dataclasses.replace(self, parts=merge_parts(self.parts, count))


def _assets() -> Path:
    return Path(str(resources.files("selgrasp") / "assets" / "objects"))


def _check(name: str) -> str:
    if name not in OBJECTS:
        raise ValueError(f"name: expected one of {list(OBJECTS)}, got {name!r}")
    return name


def object_file(name: str) -> Path:
    """The bundled mesh file of one of ``OBJECTS``."""
    return _assets() / f"{_check(name)}.obj"


@functools.cache
def object_mesh(name: str) -> trimesh.Trimesh:
    """The object's mesh, metres, z up, resting on z = 0 (``gearbox`` is not watertight, as it came)."""
    return trimesh.load(_assets() / f"{_check(name)}.obj", force="mesh")


@functools.cache
def convex_parts(name: str) -> tuple[np.ndarray, ...]:
    """The shipped CoACD decomposition: one ``(V_k, 3)`` array of hull vertices per part, metres."""
    path = _assets() / f"{_check(name)}.parts.npz"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing; build it with `python -m selgrasp.sim.objects {name}`")
    with np.load(path) as data:
        return tuple(data[f"part{k}"] for k in range(len(data.files)))


@functools.cache
def bundled_object(name: str) -> SimObject:
    """One of the six paper objects (``OBJECTS``) with its shipped convex parts and PLA mass."""
    return SimObject(name, object_mesh(name), convex_parts(name), object_mass(name))


def as_sim_object(item: str | SimObject) -> SimObject:
    """A bundled object's name or a ``SimObject``, as a ``SimObject``."""
    return item if isinstance(item, SimObject) else bundled_object(item)


def merge_parts(parts: tuple[np.ndarray, ...], count: int) -> tuple[np.ndarray, ...]:
    """At most ``count`` convex parts: ``parts`` grouped by k-means on their centres (seeded), each group's
    convex hull (fills the concavities between grouped parts; for MJX, whose compile time and memory grow
    with the number of mesh pairs)."""
    if len(parts) <= count:
        return parts
    centres = np.stack([p.mean(axis=0) for p in parts])
    _, labels = kmeans2(centres, count, seed=0, minit="++")
    groups = [np.concatenate([p for p, k in zip(parts, labels, strict=True) if k == c]) for c in range(count)]
    return tuple(trimesh.convex.convex_hull(g).vertices for g in groups if len(g))


def load_object(path) -> SimObject:
    """A ``SimObject`` from any mesh file trimesh reads (OBJ, STL, PLY; metres, z up, as printed), named by
    the file's stem: one of the bundled files gives the bundled object; any other is moved to rest on z = 0
    centred on the z axis and decomposed with CoACD (slow), its mass PLA x fill of its volume."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"objects: {path} is not a file")
    if path.stem in OBJECTS and path.resolve() == (_assets() / f"{path.stem}.obj").resolve():
        return bundled_object(path.stem)
    mesh = trimesh.load(path, force="mesh")
    if len(mesh.faces) == 0:
        raise ValueError(f"objects: {path} holds no triangles")
    extent = float(np.ptp(mesh.vertices, axis=0).max())
    if not 0.005 <= extent <= 0.5:
        raise ValueError(f"objects: {path} is {extent:.4g} units across; expected metres (an object 5 mm-50 cm)")
    low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    mesh.apply_translation([-(low[0] + high[0]) / 2, -(low[1] + high[1]) / 2, -low[2]])
    parts = tuple(decompose_mesh(mesh))
    return SimObject(path.stem, mesh, parts, _printed_mass(mesh, parts))


def object_mass(name: str) -> float:
    """kg: the bundled object's printed mass (``_printed_mass``)."""
    return _printed_mass(object_mesh(name), convex_parts(name))


def _printed_mass(mesh: trimesh.Trimesh, parts) -> float:
    """kg: the mesh's volume (the convex parts' summed volume where it is not watertight) x PLA x fill."""
    volume = mesh.volume if mesh.is_watertight else sum(trimesh.convex.convex_hull(p).volume for p in parts)
    return float(abs(volume) * PLA_DENSITY * FILL_FRACTION)


def decompose(name: str, seed: int = 0) -> list[np.ndarray]:
    """Run CoACD on the bundled object's mesh (``decompose_mesh``)."""
    return decompose_mesh(object_mesh(name), seed)


def decompose_mesh(mesh: trimesh.Trimesh, seed: int = 0) -> list[np.ndarray]:
    """Run CoACD on ``mesh``; returns the hull vertices of each part (slow: seconds to a minute)."""
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(mesh.vertices, mesh.faces), threshold=COACD_THRESHOLD,
                            max_convex_hull=MAX_PARTS, seed=seed)
    return [np.asarray(trimesh.convex.convex_hull(v).vertices, np.float32) for v, _ in parts]


def main(argv: list[str] | None = None) -> None:
    import sys

    names = (argv if argv is not None else sys.argv[1:]) or list(OBJECTS)
    for name in names:
        parts = decompose(name)
        np.savez_compressed(_assets() / f"{name}.parts.npz", **{f"part{k}": p for k, p in enumerate(parts)})
        print(f"{name}: {len(parts)} parts, {sum(len(p) for p in parts)} hull vertices")


if __name__ == "__main__":
    main()
