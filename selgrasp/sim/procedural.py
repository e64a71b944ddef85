"""Procedural training objects for the learned grasp generator: never the six paper objects (the test set).

Every object is built as a union of convex parts (boxes, cylinders, superquadrics, sectors of thin walls), so
MuJoCo collides it exactly as drawn and no convex decomposition is needed. Kinds (``KINDS``):
box, cylinder, superquadric (convex, exponents 0.3-1.8), union (2-4 primitives touching: L, T, dumbbell shapes),
bracket (L or U extrusions of plates), gear (hub and teeth, optionally a bore), clamp (C frame with a screw),
vessel (thin-walled body of revolution with a floor), cup (thin-walled open box: a difference of two boxes), frame
(a plate with a rectangular hole); and, in ``TABLE_KINDS``, what real tables show besides: tube (an open thin-walled
cylinder), mug (a vessel with a handle), bowl (a wide shallow vessel), plate (a thin flat box or disk), banana (a
curved, tapered rod). The largest extent is drawn from ``size_range`` (paper objects: 3-12 cm),
walls and plates are 3-8 mm thick, mass is PLA x fill fraction. The object is then turned at random (it is
dropped in that pose and settles) and set to rest on z = 0.

    obj = random_object(np.random.default_rng(7))          # a SimObject
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from .objects import FILL_FRACTION, PLA_DENSITY, SimObject

KINDS = ("box", "cylinder", "superquadric", "union", "bracket", "gear", "clamp", "vessel", "cup", "frame")
# kinds a real table shows that KINDS lacks; drawn only when asked for (``random_object``'s draws from KINDS, and
# so every seed's object, stay as they were)
TABLE_KINDS = ("tube", "mug", "bowl", "plate", "banana")
LIBRARY_KIND = "mesh"  # not procedural: an object of an installed mesh package (``mesh_library``), when asked for
ALL_KINDS = KINDS + TABLE_KINDS + (LIBRARY_KIND,)


def _box(centre, half) -> np.ndarray:
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    return np.asarray(centre, float) + corners * np.asarray(half, float)


def _cylinder(centre, radius: float, half_height: float, sections: int = 20) -> np.ndarray:
    """Axis along z."""
    a = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    ring = np.column_stack([radius * np.cos(a), radius * np.sin(a)])
    return np.asarray(centre, float) + np.concatenate([np.column_stack([ring, np.full(sections, z)])
                                                       for z in (-half_height, half_height)])


def _superquadric(centre, radii, e1: float, e2: float, n: int = 10) -> np.ndarray:
    """Superellipsoid vertices (convex for exponents <= 2)."""
    def f(w, e):
        return np.sign(np.cos(w)) * np.abs(np.cos(w)) ** e, np.sign(np.sin(w)) * np.abs(np.sin(w)) ** e
    eta, omega = np.meshgrid(np.linspace(-np.pi / 2, np.pi / 2, n), np.linspace(-np.pi, np.pi, 2 * n, endpoint=False))
    ce, se = f(eta.ravel(), e1)
    co, so = f(omega.ravel(), e2)
    points = np.column_stack([ce * co, ce * so, se]) * np.asarray(radii, float)
    return np.asarray(centre, float) + np.unique(np.round(points, 9), axis=0)


def _wall_ring(radii_z, thickness: float, sections: int) -> list[np.ndarray]:
    """Thin wall of revolution about z: the profile ``radii_z`` ((K, 2) outer radius, height), cut into
    ``sections`` sectors per band; each piece is the hull of its 8 corners."""
    a = np.linspace(0, 2 * np.pi, sections + 1)
    parts = []
    for (r0, z0), (r1, z1) in zip(radii_z[:-1], radii_z[1:], strict=True):
        for a0, a1 in zip(a[:-1], a[1:], strict=True):
            parts.append(np.array([((r - inner) * np.cos(t), (r - inner) * np.sin(t), z)
                                   for r, z in ((r0, z0), (r1, z1)) for inner in (0.0, thickness) for t in (a0, a1)]))
    return parts


def _rotate_z(parts, angle: float) -> list[np.ndarray]:
    R = Rotation.from_euler("z", angle).as_matrix()
    return [p @ R.T for p in parts]


def _primitive(rng, size: float) -> np.ndarray:
    kind = rng.integers(3)
    half = rng.uniform(0.15, 0.5, 3) * size
    if kind == 0:
        return _box((0, 0, 0), half)
    if kind == 1:
        return _cylinder((0, 0, 0), half[0], half[2])
    return _superquadric((0, 0, 0), half, *rng.uniform(0.3, 1.8, 2))


def _parts(kind: str, rng: np.random.Generator) -> list[np.ndarray]:
    """Convex parts of one object of ``kind``, unit-ish size (scaled afterwards)."""
    u = rng.uniform
    t = u(0.06, 0.16)  # wall / plate thickness relative to the size 1
    if kind == "box":
        return [_box((0, 0, 0), u(0.1, 0.5, 3))]
    if kind == "cylinder":
        return [_cylinder((0, 0, 0), u(0.1, 0.5), u(0.1, 0.5))]
    if kind == "superquadric":
        return [_superquadric((0, 0, 0), u(0.15, 0.5, 3), *u(0.3, 1.8, 2))]
    if kind == "union":
        parts = [_primitive(rng, 1.0)]
        for _ in range(rng.integers(1, 4)):
            nxt = _primitive(rng, 1.0)
            anchor = parts[rng.integers(len(parts))]
            direction = Rotation.random(random_state=rng).apply([1.0, 0, 0])
            reach = (anchor - anchor.mean(0)) @ direction
            back = (nxt - nxt.mean(0)) @ direction
            shift = anchor.mean(0) + direction * (reach.max() - 0.3 * (back.max() - back.min()) - back.min())
            parts.append(nxt - nxt.mean(0) + shift)
        return parts
    if kind == "bracket":
        length, height, width = u(0.4, 1.0), u(0.3, 0.6), u(0.2, 0.5)
        parts = [_box((0, 0, t / 2), (length / 2, width / 2, t / 2)),
                 _box((-length / 2 + t / 2, 0, height / 2), (t / 2, width / 2, height / 2))]
        if rng.random() < 0.5:  # U
            parts.append(_box((length / 2 - t / 2, 0, height / 2), (t / 2, width / 2, height / 2)))
        return parts
    if kind == "gear":
        radius, half = u(0.25, 0.5), u(0.05, 0.2)
        teeth = int(rng.integers(8, 20))
        tooth = (u(0.05, 0.12), np.pi * radius / teeth * 0.5, half)
        bore = u(0.08, 0.5) * radius if rng.random() < 0.5 else 0.0
        if bore:
            parts = _wall_ring(np.array([[radius, -half], [radius, half]]), radius - bore, 12)
        else:
            parts = [_cylinder((0, 0, 0), radius, half, sections=2 * teeth)]
        for k in range(teeth):
            parts += _rotate_z([_box((radius + tooth[0] / 2 - 0.01, 0, 0), (tooth[0] / 2 + 0.01, *tooth[1:]))],
                               2 * np.pi * k / teeth)
        return parts
    if kind == "clamp":
        span, reach, width = u(0.5, 1.0), u(0.3, 0.6), u(0.12, 0.3)
        parts = [_box((0, 0, 0), (t, width / 2, span / 2 + t)),
                 _box((reach / 2, 0, span / 2), (reach / 2 + t, width / 2, t)),
                 _box((reach / 2, 0, -span / 2), (reach / 2 + t, width / 2, t)),
                 _cylinder((reach * 0.7, 0, 0), t * 0.6, span / 2)]
        return parts
    if kind == "vessel":
        height, radius = u(0.5, 1.0), u(0.15, 0.4)
        bands = int(rng.integers(2, 5))
        z = np.linspace(0, height, bands + 1)
        bulge = u(-0.3, 0.5)
        r = radius * (1 + bulge * np.sin(np.pi * z / height))
        wall = u(0.03, 0.06)
        parts = _wall_ring(np.column_stack([r, z]), wall, int(rng.integers(8, 13)))
        return parts + [_cylinder((0, 0, wall / 2), r[0], wall / 2)]
    if kind == "cup":
        sx, sy, sz, wall = u(0.2, 0.5), u(0.2, 0.5), u(0.2, 0.5), u(0.03, 0.07)
        return [_box((0, 0, wall / 2), (sx, sy, wall / 2)),
                _box((sx - wall / 2, 0, sz / 2), (wall / 2, sy, sz / 2)),
                _box((-sx + wall / 2, 0, sz / 2), (wall / 2, sy, sz / 2)),
                _box((0, sy - wall / 2, sz / 2), (sx - wall, wall / 2, sz / 2)),
                _box((0, -sy + wall / 2, sz / 2), (sx - wall, wall / 2, sz / 2))]
    if kind == "frame":
        sx, sy, rim = u(0.3, 0.5), u(0.3, 0.5), u(0.08, 0.15)
        return [_box((0, sy - rim / 2, 0), (sx, rim / 2, t / 2)), _box((0, -sy + rim / 2, 0), (sx, rim / 2, t / 2)),
                _box((sx - rim / 2, 0, 0), (rim / 2, sy - rim, t / 2)),
                _box((-sx + rim / 2, 0, 0), (rim / 2, sy - rim, t / 2))]
    return _table_parts(kind, rng)


def _table_parts(kind: str, rng: np.random.Generator) -> list[np.ndarray]:
    """``_parts`` of the kinds in ``TABLE_KINDS``."""
    u = rng.uniform
    if kind == "tube":
        radius, half, wall = u(0.1, 0.3), u(0.3, 0.5), u(0.03, 0.06)
        return _wall_ring(np.array([[radius, -half], [radius, half]]), wall, int(rng.integers(8, 13)))
    if kind == "mug":
        height, radius, wall = u(0.5, 0.9), u(0.25, 0.4), u(0.03, 0.06)
        parts = _wall_ring(np.array([[radius, 0.0], [radius, height]]), wall, 10)
        parts.append(_cylinder((0, 0, wall / 2), radius, wall / 2))
        reach, thick = u(0.15, 0.3) * height, u(0.05, 0.08)  # the handle: a half ring beside the wall
        angles = np.linspace(-np.pi / 2, np.pi / 2, 6)
        arc = np.column_stack([radius - wall / 2 + reach * np.cos(angles), np.zeros(6),
                               height / 2 + 0.3 * height * np.sin(angles)])
        cube = _box((0, 0, 0), (thick / 2, thick / 2, thick / 2))
        return parts + [np.concatenate([a + cube, b + cube]) for a, b in zip(arc[:-1], arc[1:], strict=True)]
    if kind == "bowl":
        radius, height, wall = u(0.4, 0.5), u(0.15, 0.3), u(0.03, 0.05)
        z = np.linspace(0.0, height, 4)
        r = radius * (u(0.45, 0.7) + (1 - u(0.45, 0.7)) * np.sin(0.5 * np.pi * z / height))
        return _wall_ring(np.column_stack([r, z]), wall, 12) + [_cylinder((0, 0, wall / 2), r[0], wall / 2)]
    if kind == "plate":
        thick = u(0.02, 0.06)
        if rng.random() < 0.5:
            return [_box((0, 0, 0), (u(0.2, 0.5), u(0.1, 0.4), thick / 2))]
        return [_cylinder((0, 0, 0), u(0.2, 0.5), thick / 2, sections=24)]
    if kind == "banana":  # tapered disks along an arc, each pair's hull a segment
        bend, thick, count = u(0.5, 1.2), u(0.06, 0.12), int(rng.integers(5, 8))
        angles = np.linspace(-bend / 2, bend / 2, count + 1)
        centres = np.column_stack([np.sin(angles), np.zeros_like(angles), -np.cos(angles)]) / bend
        taper = thick * (0.55 + 0.45 * np.cos(np.pi * np.linspace(-0.5, 0.5, count + 1)))
        a = np.linspace(0, 2 * np.pi, 10, endpoint=False)

        def disk(k):  # in the plane across the arc's tangent
            tangent = np.array([np.cos(angles[k]), 0.0, np.sin(angles[k])])
            side = np.cross(tangent, [0.0, 1.0, 0.0])
            return centres[k] + taper[k] * (np.cos(a)[:, None] * side + np.sin(a)[:, None] * [0.0, 1.0, 0.0])

        return [np.concatenate([disk(k), disk(k + 1)]) for k in range(count)]
    raise ValueError(f"kind: expected one of {list(ALL_KINDS)}, got {kind!r}")


def random_object(rng: np.random.Generator, kind: str | None = None, size_range=(0.03, 0.12),
                  name: str | None = None) -> SimObject:
    """A random object of ``kind`` (of ``KINDS`` or ``TABLE_KINDS``, or "mesh": a training object of the installed
    mesh library, ``mesh_library``; default: drawn from ``KINDS``) whose largest extent (of its bounding box as
    built, before it is turned) is drawn uniformly from ``size_range`` (m), turned at random and resting on z = 0;
    ``name`` defaults to the kind."""
    kind = kind if kind is not None else KINDS[rng.integers(len(KINDS))]
    if kind == LIBRARY_KIND:
        from .mesh_library import library_object  # reads the library's files: only where asked for

        return library_object(rng, size_range, name=name or kind)
    if kind not in KINDS + TABLE_KINDS:
        raise ValueError(f"kind: expected one of {list(ALL_KINDS)}, got {kind!r}")
    if not 0 < size_range[0] <= size_range[1]:
        raise ValueError(f"size_range: expected 0 < low <= high (m), got {size_range}")
    parts = _parts(kind, rng)
    points = np.concatenate(parts)
    scale = rng.uniform(*size_range) / np.ptp(points, axis=0).max()
    R = Rotation.random(random_state=rng).as_matrix()
    parts = [(p - points.mean(0)) * scale @ R.T for p in parts]
    low = min(p[:, 2].min() for p in parts)
    parts = [p - [0.0, 0.0, low] for p in parts]
    hulls = [trimesh.convex.convex_hull(p) for p in parts]
    mesh = trimesh.util.concatenate(hulls)
    mass = sum(h.volume for h in hulls) * PLA_DENSITY * FILL_FRACTION
    return SimObject(name or kind, mesh, tuple(np.asarray(h.vertices, np.float32) for h in hulls), float(mass))
