"""Every backend against the float64 NumPy oracle, over a fixed set of small odd shapes."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import BACKENDS, random_poses

import selgrasp
from selgrasp.kernels._collision_numpy import point_distances


def _case(g: int, n: int, seed: int):
    rng = np.random.default_rng(seed)
    gripper = selgrasp.load_gripper()
    poses = random_poses(rng, g)
    points = rng.uniform(-0.25, 0.25, (n, 3))
    widths = rng.uniform(0.0, gripper.max_width, g)
    return gripper, poses, points, widths


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("g", [1, 7, 64])
@pytest.mark.parametrize("n", [1, 100, 1000])
@pytest.mark.parametrize("margin", [0.0, 0.005])
def test_collision_mask_matches_oracle(backend, g, n, margin):
    gripper, poses, points, widths = _case(g, n, seed=g * 1000 + n)
    got = selgrasp.check_collisions(poses, points, gripper, widths, margin=margin, backend=backend)
    d = point_distances(gripper.sdf(), poses, widths, points)
    want = (d < margin).any(axis=1)
    assert got.shape == (g,) and got.dtype == bool
    # float32 backends may only differ where the closest point sits within 0.1 mm of the margin
    undecided = (np.abs(d - margin) < 1e-4).any(axis=1)
    np.testing.assert_array_equal(got[~undecided], want[~undecided])


def test_cases_are_mixed():
    """The parity cases above exercise both verdicts (guards against a test that cannot fail)."""
    gripper, poses, points, widths = _case(64, 100, seed=64 * 1000 + 100)
    verdict = selgrasp.check_collisions(poses, points, gripper, widths, backend="numpy")
    assert 0.1 < verdict.mean() < 0.9


@pytest.mark.parametrize("backend", [b for b in BACKENDS if b != "numpy"])
@pytest.mark.parametrize("g, n", [(7, 100), (64, 1000)])
def test_penetration_cost_matches_oracle(backend, g, n):
    gripper, poses, points, widths = _case(g, n, seed=7 + g + n)
    margin = 0.01
    from selgrasp.kernels import _collision_numpy
    want = _collision_numpy.penetration_cost(gripper.sdf(), poses, widths, points, margin)
    got = np.asarray(selgrasp.penetration_cost(poses, points, gripper, widths, margin, backend=backend))
    assert np.all(np.isfinite(got))
    assert want.max() > 0
    np.testing.assert_allclose(got, want, rtol=2e-3, atol=1e-7)


@pytest.mark.parametrize("backend", BACKENDS)
def test_other_grippers(backend):
    rng = np.random.default_rng(3)
    for name in ("robotiq_2f85", "franka_panda"):
        gripper = selgrasp.load_gripper(name)
        poses = random_poses(rng, 50, spread=0.1)
        points = rng.uniform(-0.2, 0.2, (300, 3))
        widths = rng.uniform(0, gripper.max_width, 50)
        got = selgrasp.check_collisions(poses, points, gripper, widths, backend=backend)
        d = point_distances(gripper.sdf(), poses, widths, points)
        sure = ~(np.abs(d) < 1e-4).any(axis=1)
        np.testing.assert_array_equal(got[sure], (d < 0).any(axis=1)[sure])


def test_nearest_points_and_the_cost_against_them():
    """The refinement's per-grasp point sets: the k nearest valid points (by the oracle's distances), and the
    cost against a grasp's own points equals the shared-points cost when they are all the points."""
    import jax.numpy as jnp

    from selgrasp.kernels import _collision_jax, _collision_numpy
    from selgrasp.kernels.collision import gripper_grids

    gripper, poses, points, widths = _case(16, 300, seed=11)
    valid = np.arange(300) % 5 != 0
    sdf, f32 = gripper_grids(gripper).sdf, (lambda a: jnp.asarray(a, jnp.float32))
    near, near_valid = _collision_jax.nearest_points(sdf, f32(poses), f32(widths), f32(points), 8, jnp.asarray(valid))
    d = np.where(valid, point_distances(gripper.sdf(), poses, widths, points), np.inf)
    want = np.sort(d, axis=1)[:, :8]
    got = np.sort(point_distances(gripper.sdf(), poses, widths, np.asarray(near, np.float64).reshape(-1, 3))
                  .reshape(16, 16, 8)[np.arange(16), np.arange(16)], axis=1)
    assert near.shape == (16, 8, 3) and np.all(near_valid)
    np.testing.assert_allclose(got, want, atol=2e-4)  # float32 grid look-ups: ties may swap, distances agree
    margin = 0.01
    own = _collision_jax.penetration_cost_own_points(sdf, f32(poses), f32(widths),
                                                     f32(np.broadcast_to(points, (16, 300, 3))), margin)
    shared = _collision_numpy.penetration_cost(gripper.sdf(), poses, widths, points, margin)
    assert shared.max() > 0
    np.testing.assert_allclose(np.asarray(own), shared, rtol=2e-3, atol=1e-7)
    _, short = _collision_jax.nearest_points(sdf, f32(poses), f32(widths), f32(points[:10]), 10,
                                             jnp.asarray(valid[:10]))
    assert np.all(np.asarray(short).sum(axis=1) == valid[:10].sum())  # fewer valid than k: flagged


def test_jax_backend_pads_varying_sizes_into_one_compiled_kernel():
    from selgrasp.kernels import _collision_jax

    gripper, poses, points, widths = _case(2100, 1024, seed=5)
    assert _collision_jax.grasps_per_block(1024) >= 1024  # one block: every count up to 1024 pads to 1024
    selgrasp.check_collisions(poses[:9], points[:800], gripper, widths[:9], backend="jax")  # 1024 x 1024
    before = _collision_jax.collision_mask._cache_size()
    for g, n in ((1, 801), (13, 930), (300, 1000), (1024, 1024), (2100, 900)):  # 2 100: three calls of 1 024
        got = selgrasp.check_collisions(poses[:g], points[:n], gripper, widths[:g], backend="jax")
        want = selgrasp.check_collisions(poses[:g], points[:n], gripper, widths[:g], backend="numpy")
        assert got.shape == (g,) and np.array_equal(got, want)
    assert _collision_jax.collision_mask._cache_size() == before


def test_jax_backend_pads_small_grasp_counts_to_at_most_the_floor():
    from selgrasp.kernels import _collision_jax
    from selgrasp.kernels.collision import GRASPS_PER_CALL, _padded_grasps

    for n_points in (2, 1024, 49_152, 1 << 22):
        per_block = _collision_jax.grasps_per_block(n_points)
        floor = _padded_grasps(1, n_points)
        assert floor <= min(GRASPS_PER_CALL, per_block) and floor & (floor - 1) == 0  # one block at most
        assert 2 * floor > min(GRASPS_PER_CALL, per_block)  # the largest such power of two
        assert _padded_grasps(floor, n_points) == floor and _padded_grasps(floor + 1, n_points) == 2 * floor


@pytest.mark.parametrize("margin", [0.0, 0.01])
def test_jax_mask_of_the_boxes_pairs_equals_every_pairs_verdict(margin):
    """The box cull drops only pairs that cannot hit: the verdicts of every pair's distance, over several
    grasp blocks (on a CPU a block holds 2**20 pairs), the last one padded, several loop steps per block,
    with invalid grasps and points."""
    import jax.numpy as jnp

    from selgrasp.kernels import _collision_jax
    from selgrasp.kernels.collision import _kernel_grids

    gripper, poses, points, widths = _case(300, 5000, seed=17)
    block = _collision_jax._block_size(300, 5000)
    grasp_valid, point_valid = np.arange(300) % 7 != 3, np.arange(5000) % 11 != 5
    P, W, X = (jnp.asarray(a, jnp.float32) for a in (poses, widths, points))
    grids = _kernel_grids(gripper)
    sdf = grids.sdf
    near = np.asarray(_collision_jax._near_boxes(grids, P[:block], W[:block], X)) & point_valid
    assert block < 300 and near[grasp_valid[:block]].sum() > 2 * block * 5000 // _collision_jax._CHUNK_FRACTION
    every = np.asarray(_collision_jax._distances(sdf, P, W, X)) < margin
    want = (every & point_valid).any(axis=1) & grasp_valid
    got = np.asarray(_collision_jax.collision_mask(grids, P, W, X, margin, grasp_valid, point_valid))
    assert got.dtype == bool and got.shape == (300,) and 0.1 < got.mean() < 0.9
    np.testing.assert_array_equal(got, want)
    assert not np.asarray(_collision_jax.collision_mask(grids, P, W, X + 10.0, margin)).any()  # no candidate


@pytest.mark.parametrize("name", ["robotiq_2f140", "franka_panda"])
def test_coarse_bounds_enclose_every_lookup(name):
    """The bound grids hold the least and greatest value the trilinear lookup takes in each block of cells:
    checked at random points of each grid's box and on its upper faces; outside the box both are 1 m."""
    import jax.numpy as jnp

    from selgrasp.kernels import _collision_jax
    from selgrasp.kernels.sdf_grid import grid_box, grid_lookup

    sdf = selgrasp.load_gripper(name).sdf()
    rng = np.random.default_rng(3)
    for grid in (sdf.fixed, sdf.finger):
        lo, hi = grid_box(np, grid, np.float64)
        q = rng.uniform(lo, hi, (20_000, 3))
        axes = rng.integers(0, 3, 500)
        q[np.arange(500), axes] = hi[axes]  # some on the upper faces
        value = grid_lookup(np, grid, q, np.float64)
        bounds = np.asarray(_collision_jax._grid_bounds(grid, jnp.asarray(_collision_jax.coarse_bounds(grid)),
                                                        jnp.asarray(q, jnp.float32)))
        assert np.all(bounds[:, 0] <= value + 1e-6) and np.all(bounds[:, 1] >= value - 1e-6)
        assert np.mean(bounds[:, 1] - bounds[:, 0]) < 0.01  # tight: a block is 4 cells (6 mm) wide
        outside = np.asarray(_collision_jax._grid_bounds(grid, jnp.asarray(_collision_jax.coarse_bounds(grid)),
                                                         jnp.asarray([hi + 0.01], jnp.float32)))
        np.testing.assert_array_equal(outside, [[1.0, 1.0]])


def test_jax_culled_cost_and_its_gradients_equal_every_pairs():
    """The culled cost and its own reverse-mode rule against plain autodiff of every pair's cost: values
    and the gradients in poses, widths and points, over several grasp blocks, with invalid grasps and
    points; the pose gradient is the same whether or not the points are differentiated too."""
    import jax
    import jax.numpy as jnp

    from selgrasp.kernels import _collision_jax
    from selgrasp.kernels.collision import _kernel_grids

    gripper, poses, points, widths = _case(300, 4000, seed=23)
    margin = 0.01
    grasp_valid, point_valid = np.arange(300) % 7 != 3, np.arange(4000) % 11 != 5
    P, W, X = (jnp.asarray(a, jnp.float32) for a in (poses, widths, points))
    grids = _kernel_grids(gripper)
    weights = jnp.asarray(np.random.default_rng(0).uniform(0.5, 2.0, 300), jnp.float32)

    def culled(P, W, X):
        return jnp.sum(weights * _collision_jax.penetration_cost(grids, P, W, X, margin, grasp_valid, point_valid))

    def every_pair(P, W, X):
        depth = jnp.maximum(margin - _collision_jax._distances(grids.sdf, P, W, X), 0.0)
        cost = jnp.sum(jnp.where(point_valid, depth * depth, 0.0), axis=1)
        return jnp.sum(weights * jnp.where(grasp_valid, cost, 0.0))

    assert _collision_jax._block_size(300, 4000) < 300 and float(every_pair(P, W, X)) > 0
    got, grads = jax.jit(jax.value_and_grad(culled, argnums=(0, 1, 2)))(P, W, X)
    want, expected = jax.value_and_grad(every_pair, argnums=(0, 1, 2))(P, W, X)
    np.testing.assert_allclose(float(got), float(want), rtol=1e-4)
    for g, e in zip(grads, expected, strict=True):
        np.testing.assert_allclose(np.asarray(g), np.asarray(e), rtol=1e-3, atol=1e-3 * float(jnp.abs(e).max()))
    poses_only = jax.jit(jax.grad(culled))(P, W, X)  # one walk instead of two
    np.testing.assert_allclose(np.asarray(poses_only), np.asarray(grads[0]), rtol=1e-5, atol=1e-7)
    scenes = jnp.stack([X, X + 5.0])  # the second scene far away: no cost, no gradient
    mapped = jax.vmap(jax.grad(culled, argnums=2), in_axes=(None, None, 0))(P, W, scenes)
    np.testing.assert_allclose(np.asarray(mapped[0]), np.asarray(grads[2]), rtol=1e-4,
                               atol=1e-5 * float(jnp.abs(grads[2]).max()))
    assert not np.asarray(mapped[1]).any()


@pytest.mark.skipif("warp" not in BACKENDS, reason="needs warp-lang")
@pytest.mark.parametrize("n", [1, 5, 1003, 2500])  # fewer points than a tile, a last group part-filled
@pytest.mark.parametrize("margin", [0.0, 0.01])
def test_warp_tiled_kernel_matches_the_oracle(n, margin):
    """The tiles' two passes (the CUDA check) run on the CPU, from Warp with a full pair list, a short one
    (the rest walked in the first pass) and none, and inside ``jax.jit`` with padding points: the float64
    oracle's verdicts wherever no point is within 0.1 mm of the surface, for the 2F-140 and a one-mesh hand."""
    import jax
    import jax.numpy as jnp
    import warp as wp

    from selgrasp.kernels import _collision_warp_tiles as tiled
    from selgrasp.kernels.collision import _kernel_grids, _warp_gripper

    for name in ("robotiq_2f140", "franka_panda"):
        rng = np.random.default_rng(n)
        gripper = selgrasp.load_gripper(name)
        poses = random_poses(rng, 64)
        points = rng.uniform(-0.8, 0.8, (n, 3))  # sparse enough that some grasps are free
        widths = rng.uniform(0.0, gripper.max_width, 64)
        d = point_distances(gripper.sdf(), poses, widths, points)
        sure = ~(np.abs(d - margin) < 1e-4).any(axis=1)
        want = (d < margin).any(axis=1)
        wg = _warp_gripper(gripper, "cpu")
        tiles = wg.tiles(wp.array(points.astype(np.float32), dtype=wp.vec3, device="cpu"),
                         (points.min(axis=0), points.max(axis=0)))
        for slots in (1 << 22, 3, 0):
            out = wp.zeros(64, dtype=wp.int32, device="cpu")
            got = wg.collide_tiles(wp.array(poses.astype(np.float32), dtype=wp.mat44, device="cpu"),
                                   wp.array(widths.astype(np.float32), dtype=float, device="cpu"), tiles, margin,
                                   out, pair_slots=slots).numpy().astype(bool)
            np.testing.assert_array_equal(got[sure], want[sure])
        grids = _kernel_grids(gripper)
        padded = np.concatenate([points, rng.uniform(-0.05, 0.05, (9, 3))])  # invalid points inside the hands
        got = jax.jit(tiled.jax_collision_mask)(
            tiled.grip_arrays(jnp, grids.sdf, grids.lipschitz), *(jnp.asarray(a, jnp.float32) for a in
                                                                   (poses, widths, padded)),
            jnp.arange(len(padded)) < n, jnp.float32(margin))
        np.testing.assert_array_equal(np.asarray(got)[sure], want[sure])
        assert n < 1000 or 0.05 < want.mean() < 0.95


def test_near_boxes_hold_every_node_below_the_band_and_split_a_one_mesh_hand():
    """Every grid node below the band lies inside one of its grid's near boxes (so outside them a lookup is at
    least the band); the 2F-140 merged into one mesh gets one box per finger side, not one over the gap;
    the JAX verdicts for that hand equal the oracle's."""
    import trimesh

    from selgrasp.kernels import _collision_jax
    from selgrasp.kernels.collision import _kernel_grids

    parts = selgrasp.load_gripper()
    one = selgrasp.GripperModel.from_mesh(trimesh.util.concatenate(parts.collision_parts()), parts.max_width,
                                          parts.tcp_depth, name="robotiq_2f140_merged", voxel_size=0.0015)
    for gripper in (parts, one):
        sdf = gripper.sdf()
        for grid in (sdf.fixed, sdf.finger):
            boxes = _collision_jax.near_boxes(grid, float(sdf.band))
            nodes = np.argwhere(np.asarray(grid.values, np.float64) < sdf.band) * grid.voxel_size + grid.origin
            inside = np.zeros(len(nodes), bool)
            for lo, hi in boxes:
                inside |= np.all((nodes >= lo) & (nodes <= hi), axis=1)
            assert inside.all()
    assert len(_collision_jax.near_boxes(one.sdf().fixed, float(one.sdf().band))) == 3
    assert len(_collision_jax.near_boxes(one.sdf().finger, float(one.sdf().band))) == 0  # no finger: far
    assert len(_collision_jax.near_boxes(parts.sdf().fixed, float(parts.sdf().band))) == 1

    rng = np.random.default_rng(29)
    poses, points = random_poses(rng, 200), rng.uniform(-0.8, 0.8, (3000, 3))  # some grasps free
    widths = np.full(200, one.max_width)
    got = selgrasp.check_collisions(poses, points, one, widths, backend="jax")
    d = point_distances(one.sdf(), poses, widths, points)
    sure = ~(np.abs(d) < 1e-4).any(axis=1)
    np.testing.assert_array_equal(got[sure], (d < 0).any(axis=1)[sure])
    assert 0.05 < got.mean() < 0.95 and _kernel_grids(one).fixed_boxes.shape == (3, 2, 3)
