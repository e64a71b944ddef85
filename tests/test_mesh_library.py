"""The installed mesh library (pybullet_data's random_urdfs): its pieces are convex, the training and held-out
splits are disjoint, objects follow the size range, rest on z = 0 and settle in the cell."""

import numpy as np
import pytest
import trimesh

pytest.importorskip("pybullet_data", reason="needs pybullet_data (pip install pybullet: the 'meshes' extra)")

from selgrasp.sim.mesh_library import LIBRARY_SIZE, library_indices, library_object, library_pieces  # noqa: E402
from selgrasp.sim.objects import MAX_PARTS  # noqa: E402
from selgrasp.sim.procedural import random_object  # noqa: E402


def test_the_pieces_are_convex_as_stored():
    for index in (0, 123, 999):
        for piece in library_pieces(index):
            hull = trimesh.convex.convex_hull(piece)
            # every stored vertex lies on its piece's hull (a concave piece would have some inside)
            assert np.abs(trimesh.proximity.signed_distance(hull, piece)).max() < 1e-6 * np.ptp(piece).max() + 1e-9


def test_the_held_out_objects_are_every_tenth_and_never_drawn_for_training():
    held, train = library_indices(True), library_indices(False)
    assert len(held) == LIBRARY_SIZE // 10 and set(held) | set(train) == set(range(LIBRARY_SIZE))
    assert not set(held) & set(train) and (held % 10 == 9).all()
    rng = np.random.default_rng(0)
    drawn = {library_object(rng).name for _ in range(100)}
    assert len(drawn) > 50 and not {f"mesh_{i:03d}" for i in held} & drawn
    assert {library_object(rng, held_out=True).name for _ in range(20)} <= {f"mesh_{i:03d}" for i in held}


def test_an_object_follows_the_size_range_rests_on_the_bed_and_settles():
    obj = library_object(np.random.default_rng(4), size_range=(0.05, 0.06), index=123)
    assert obj.name == "mesh_123" and len(obj.parts) <= MAX_PARTS < len(library_pieces(123))
    extent = np.ptp(obj.mesh.vertices, axis=0).max()
    assert 0.05 / np.sqrt(3) <= extent <= 0.06 * np.sqrt(3)
    assert abs(obj.mesh.vertices[:, 2].min()) < 1e-9 and 1e-4 < obj.mass < 1.0
    assert random_object(np.random.default_rng(4), "mesh").name == "mesh"  # as the procedural kinds are named
    pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")
    from selgrasp.sim.cell import build_cell, object_poses, settle

    cell = build_cell([obj], seed=0, frame=False)
    assert settle(cell, max_seconds=6.0)
    T = object_poses(cell)[0]
    assert abs((obj.mesh.vertices @ T[:3, :3].T + T[:3, 3])[:, 2].min() - cell.printer.bed_top) < 0.003


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="index"):
        library_pieces(LIBRARY_SIZE)
    with pytest.raises(ValueError, match="size_range"):
        library_object(np.random.default_rng(0), size_range=(0.1, 0.05))
