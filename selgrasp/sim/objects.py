"""The six Dex-Net 2.0 "adversarial" test objects of the paper, as meshes and as convex parts for MuJoCo.

Meshes (metres, z up, resting on z = 0) are copied from the project's shared data into
``selgrasp/assets/objects``. MuJoCo collides a mesh as its convex hull, so each object is decomposed into
convex parts with CoACD (threshold 0.08, at most 32 parts; FACTS.md section 5). The decomposition takes
6-80 s per object, so it ships with the package (``<name>.parts.npz``, hull vertices only) and is rebuilt with
``python -m selgrasp.sim.objects``. MuJoCo caps every hull at 64 vertices (the MJX limit) when compiling.
"""

from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path

import numpy as np
import trimesh
from scipy.cluster.vq import kmeans2

OBJECTS = ("bar_clamp", "gearbox", "nozzle", "part1", "part3", "vase")
PLA_DENSITY = 1240.0  # kg/m^3
FILL_FRACTION = 0.4  # printed parts weigh 30-50 % of solid PLA (FACTS.md section 5)
COACD_THRESHOLD = 0.08
MAX_PARTS = 32


def _assets() -> Path:
    return Path(str(resources.files("selgrasp") / "assets" / "objects"))


def _check(name: str) -> str:
    if name not in OBJECTS:
        raise ValueError(f"name: expected one of {list(OBJECTS)}, got {name!r}")
    return name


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
def merged_parts(name: str, count: int) -> tuple[np.ndarray, ...]:
    """At most ``count`` convex parts: the shipped ones grouped by k-means on their centres (seeded), each
    group's convex hull (fills the concavities between grouped parts; for MJX, whose compile time and memory
    grow with the number of mesh pairs)."""
    parts = convex_parts(name)
    if len(parts) <= count:
        return parts
    centres = np.stack([p.mean(axis=0) for p in parts])
    _, labels = kmeans2(centres, count, seed=0, minit="++")
    groups = [np.concatenate([p for p, k in zip(parts, labels, strict=True) if k == c]) for c in range(count)]
    return tuple(trimesh.convex.convex_hull(g).vertices for g in groups if len(g))


def object_mass(name: str) -> float:
    """kg: the volume of the convex parts (their union's volume for a non-watertight mesh) x PLA x fill."""
    mesh = object_mesh(name)
    volume = mesh.volume if mesh.is_watertight else sum(trimesh.convex.convex_hull(p).volume
                                                        for p in convex_parts(name))
    return float(volume * PLA_DENSITY * FILL_FRACTION)


def decompose(name: str, seed: int = 0) -> list[np.ndarray]:
    """Run CoACD on the object's mesh; returns the hull vertices of each part (slow: seconds to a minute)."""
    import coacd

    coacd.set_log_level("error")
    mesh = object_mesh(name)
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
