"""Perception kernels (stages 4-8) against Open3D, the reference named by the issue."""

import jax
import jax.numpy as jnp
import numpy as np
import open3d as o3d
import pytest

from selgrasp.kernels.backproject import backproject, random_subset
from selgrasp.kernels.normals import contour_normals, estimate_normals
from selgrasp.kernels.outliers import statistical_inliers
from selgrasp.kernels.voxel import MAX_CELLS, voxel_downsample
from selgrasp.sim import synthetic

K = np.array([[384.2, 0, 31.5], [0, 384.2, 23.6], [0, 0, 1]], np.float32)


def cloud(points):
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))


def test_backprojection_equals_open3d():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.2, 2.0, (48, 64)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = 0.0
    points, valid = map(np.asarray, backproject(depth, K, None, 0.0, 1.5))
    intrinsic = o3d.camera.PinholeCameraIntrinsic(64, 48, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    ref = o3d.geometry.PointCloud.create_from_depth_image(o3d.geometry.Image(depth), intrinsic, depth_scale=1.0,
                                                          depth_trunc=1.5)
    np.testing.assert_allclose(points[valid], np.asarray(ref.points), atol=1e-5)  # same row-major order


def test_mask_and_depth_range_select_pixels():
    depth = np.full((4, 5), 0.5, np.float32)
    depth[0, 0] = 0.1
    mask = np.zeros((4, 5), bool)
    mask[:2] = True
    _, valid = backproject(depth, K, mask, 0.15, 1.0)
    expected = mask.copy()
    expected[0, 0] = False
    np.testing.assert_array_equal(np.asarray(valid), expected.reshape(-1))


def test_random_subset_is_uniform_without_replacement_and_reproducible():
    points = jnp.arange(300.0).reshape(100, 3)
    valid = jnp.arange(100) % 3 == 0  # 34 valid
    p, v, index = map(np.asarray, random_subset(jax.random.key(1), points, valid, 50))
    assert v.sum() == 34 and len(set(index[v])) == 34 and np.all(index[v] % 3 == 0)
    np.testing.assert_array_equal(p[v], np.asarray(points)[index[v]])
    _, _, again = random_subset(jax.random.key(1), points, valid, 50)
    np.testing.assert_array_equal(index, np.asarray(again))
    _, v_small, _ = random_subset(jax.random.key(1), points, valid, 10)
    assert np.asarray(v_small).all()


@pytest.mark.parametrize("nb_neighbors,std_ratio", [(20, 2.0), (5, 0.5), (12, 1.0)])
def test_statistical_outlier_removal_equals_open3d(nb_neighbors, std_ratio):
    rng = np.random.default_rng(nb_neighbors)
    points = np.concatenate([rng.normal(0, 0.01, (900, 3)), rng.uniform(-0.1, 0.1, (60, 3))]).astype(np.float32)
    valid = rng.random(len(points)) > 0.1
    inliers = np.asarray(statistical_inliers(jnp.asarray(points), jnp.asarray(valid), nb_neighbors, std_ratio))
    _, kept = cloud(points[valid]).remove_statistical_outlier(nb_neighbors, std_ratio)
    expected = np.zeros(int(valid.sum()), bool)
    expected[kept] = True
    assert not inliers[~valid].any()
    np.testing.assert_array_equal(inliers[valid], expected)


def test_voxel_downsampling_equals_open3d():
    rng = np.random.default_rng(2)
    points = rng.uniform(-0.3, 0.4, (20000, 3)).astype(np.float32)
    valid = rng.random(len(points)) > 0.2
    centroids, occupied, count, overflow = map(np.asarray, voxel_downsample(jnp.asarray(points),
                                                                            jnp.asarray(valid), 0.02))
    ref = np.asarray(cloud(points[valid]).voxel_down_sample(0.02).points)
    ours = centroids[occupied]
    assert not overflow and count == len(ref) == len(ours) and not occupied[count:].any()
    order = lambda p: p[np.lexsort(np.round(p, 5).T[::-1])]  # noqa: E731
    np.testing.assert_allclose(order(ours), order(ref), atol=1e-6)


def test_voxel_overflow_is_reported():
    points = jnp.array([[0.0, 0.0, 0.0], [MAX_CELLS * 0.01 + 0.1, 0.0, 0.0]])
    *_, overflow = voxel_downsample(points, jnp.ones(2, bool), 0.01)
    assert bool(overflow)


def test_normals_match_open3d_and_face_the_camera():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(1500, 3))
    points = (np.array([0, 0, 0.5]) + 0.05 * d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    normals = np.asarray(estimate_normals(jnp.asarray(points), jnp.ones(len(points), bool), 20))
    ref = cloud(points)
    ref.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
    ref.orient_normals_towards_camera_location(np.zeros(3))
    angle = np.degrees(np.arccos(np.clip(np.sum(normals * np.asarray(ref.normals), axis=1), -1, 1)))
    assert angle.max() < 2.0
    assert np.all(np.sum(normals * -points, axis=1) >= 0)


def test_contour_normals_are_exact_on_a_cylinder_silhouette():
    scene = synthetic.render(noise=False)
    mask, depth, K_scene = scene["masks"]["cylinder"], scene["depth"], scene["K"]
    normals, on = map(np.asarray, contour_normals(mask, depth, K_scene))
    points, valid = map(np.asarray, backproject(depth, K_scene.astype(np.float32)))
    T = scene["T_base_camera"]
    p_base = points[on] @ T[:3, :3].T + T[:3, 3]
    axis_xy = scene["meshes"]["cylinder"].centroid[:2]
    side = p_base[:, 2] < 0.085  # below the top face: the side's silhouette
    # The two silhouette normals of a vertical cylinder: horizontal unit d with (axis - camera)_xy . d = -R.
    w = axis_xy - T[:2, 3]
    w_hat, ratio = w / np.linalg.norm(w), 0.025 / np.linalg.norm(w)
    across = np.array([-w_hat[1], w_hat[0]])
    candidates = [-ratio * w_hat + sign * np.sqrt(1 - ratio**2) * across for sign in (1.0, -1.0)]
    radial = p_base[side, :2] - axis_xy
    pick = (radial @ candidates[0]) > (radial @ candidates[1])
    truth_xy = np.where(pick[:, None], candidates[0], candidates[1])
    truth = np.column_stack([truth_xy, np.zeros(len(truth_xy))]) @ T[:3, :3]  # base -> camera frame
    angle = np.degrees(np.arccos(np.clip(np.sum(normals[on][side] * truth, axis=1), -1, 1)))
    assert side.sum() > 50 and np.median(angle) < 8.0 and np.percentile(angle, 90) < 12.0  # 5.2 / 6.1 measured
    assert valid[on].all()
