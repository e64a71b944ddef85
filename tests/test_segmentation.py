"""Stage 3's weight-free segmenter and the choice of the target among its instances."""

import numpy as np
import pytest
from scipy import ndimage

from selgrasp.models.segmentation import (
    GeometricConfig,
    GeometricSegmenter,
    Instances,
    select_by_name,
    select_instance,
)
from selgrasp.models.segmentation.protocol import instances_from_masks

K = np.array([[120.0, 0, 80], [0, 120.0, 60], [0, 0, 1]])


def _scene(raised=()):
    """160 x 120 depth: a floor tilted 30 deg away from the camera, a wall behind it, and on the floor a disk
    raised 4 cm (the object) whose true mask is returned with it; ``raised``: more (mask, height m) raised."""
    v, u = np.mgrid[0:120, 0:160].astype(float)
    rays = np.stack([(u - 80) / 120, (v - 60) / 120, np.ones_like(u)], axis=-1)
    normal = np.array([0.0, -np.cos(np.radians(30)), -np.sin(np.radians(30))])  # facing the camera
    floor = -0.35 / (rays @ normal)  # n . p + 0.35 = 0 along each ray
    depth = np.where(floor > 0, np.minimum(floor, 1.2), 1.2)  # the wall at 1.2 m
    disk = np.hypot(u - 80, v - 85) < 14
    for mask, height in ((disk, 0.04), *raised):
        depth = np.where(mask, -(0.35 - height) / (rays @ normal), depth)
    return depth.astype(np.float32), disk


def test_the_object_off_the_planes_is_one_instance_with_its_contour():
    depth, disk = _scene()
    instances = GeometricSegmenter()(np.zeros((*depth.shape, 3), np.uint8), depth, K)
    mask = instances.masks[select_instance(instances, (80, 85))]
    assert (mask & disk).sum() / (mask | disk).sum() > 0.97
    u, v = np.nonzero(disk)[1], np.nonzero(disk)[0]
    np.testing.assert_allclose(instances.boxes[select_instance(instances, (80, 85))],
                               (u.min(), v.min(), u.max(), v.max()), atol=1)
    assert set(instances.labels) == {"object"} and np.all(instances.scores == 1)


def test_a_low_bridge_does_not_join_two_objects_and_a_low_object_stays():
    v, u = np.mgrid[0:120, 0:160]
    other = np.hypot(u - 135, v - 85) < 12  # a second 4 cm object
    disk = np.hypot(u - 80, v - 85) < 14
    # between them, smeared depth at their feet: from their 4 cm down to 6 mm, 4 mm a pixel (no depth jump)
    gap = ndimage.distance_transform_edt(~(disk | other))
    bridge = (abs(v - 85) < 3) & (u > 80) & (u < 135) & ~disk & ~other
    slab = (abs(u - 30) < 10) & (abs(v - 90) < 8)  # an object 1 cm high, lower than core_height
    depth, disk = _scene([(bridge, np.clip(0.04 - 0.004 * gap, 0.006, 0.04)), (other, 0.04), (slab, 0.01)])
    instances = GeometricSegmenter()(None, depth, K)
    first, second = (instances.masks[select_instance(instances, p)] for p in ((80, 85), (135, 85)))
    assert (first & disk).sum() / disk.sum() > 0.97 and (second & other).sum() / other.sum() > 0.97
    assert not (first & other).any() and not (second & disk).any()  # each may take a part of the bridge
    low = instances.masks[select_instance(instances, (30, 90))]
    assert (low & slab).sum() / (low | slab).sum() > 0.8
    joined = GeometricSegmenter(GeometricConfig(core_height=0.0))(None, depth, K)  # without the cores
    assert joined.masks[select_instance(joined, (80, 85))][85, 135]


def test_selection_by_pixel_nearest_and_bad_inputs():
    a, b = np.zeros((2, 20, 30), bool)
    a[2:5, 2:5], b[10:15, 20:25] = True, True
    instances = instances_from_masks(np.stack([a, b]), ["x", "y"], [0.9, 0.8])
    assert select_instance(instances, (3, 3)) == 0 and select_instance(instances, (22, 12)) == 1
    assert select_instance(instances, (28, 19)) == 1  # inside neither: the nearest
    assert select_instance(instances, None) == 1  # the image centre (14.5, 9.5) is nearer b
    with pytest.raises(ValueError, match="pixel"):
        select_instance(instances, (30, 5))
    with pytest.raises(ValueError, match="no instance"):
        select_instance(Instances(np.zeros((0, 20, 30), bool), np.zeros((0, 4)), np.array([]), np.array([])))
    depth, _ = _scene()
    segment = GeometricSegmenter()
    with pytest.raises(ValueError, match="depth"):
        segment(None, depth[..., None], K)
    with pytest.raises(ValueError, match="depth: expected .H, W. metres with H, W >= 1"):  # an empty image
        segment(None, np.zeros((0, 0)), K)
    with pytest.raises(ValueError, match="rgb"):
        segment(np.zeros((10, 10, 3), np.uint8), depth, K)
    with pytest.raises(ValueError, match="K"):
        segment(None, depth, K[:2])
    with pytest.raises(ValueError, match="edge_distance"):
        GeometricConfig(edge_distance=0.0)
    with pytest.raises(ValueError, match="core_height"):
        GeometricConfig(core_height=-0.01)


def test_a_rendered_printer_scene_gives_the_object():
    pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")
    from selgrasp.experiments.demo import VIEW_OFFSETS
    from selgrasp.sim.camera import look_at, render
    from selgrasp.sim.cell import build_cell, object_poses, settle
    from selgrasp.sim.objects import object_mesh

    cell = build_cell(["gearbox"], seed=1)
    settle(cell)
    T = object_poses(cell)[0]
    vertices = object_mesh("gearbox").vertices @ T[:3, :3].T + T[:3, 3]
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    rgbd = render(cell, look_at(centre + VIEW_OFFSETS[0], centre), noise=True, rng=np.random.default_rng(1))
    truth = rgbd.segmentation == 0
    v, u = np.unravel_index(np.argmax(ndimage.distance_transform_edt(truth)), truth.shape)  # its innermost pixel
    instances = GeometricSegmenter()(rgbd.rgb, rgbd.depth, rgbd.K)
    mask = instances.masks[select_instance(instances, (u, v))]
    assert (mask & truth).sum() / mask.sum() > 0.95  # nothing of the bed, walls or frame
    assert (mask & truth).sum() / (mask | truth).sum() > 0.75


def test_selection_by_name_names_what_it_found():
    a, b, c = np.zeros((3, 20, 30), bool)
    a[2:5, 2:5], b[10:15, 20:25], c[2:6, 2:6] = True, True, True
    classes = ("vase", "nozzle", "part1")
    instances = instances_from_masks(np.stack([a, b, c]), ["vase", "nozzle", "vase"], [0.9, 0.7, 0.6])
    assert select_by_name(instances, "nozzle", classes) == 1
    assert select_by_name(instances, "vase", classes) == 0  # the second vase is the same object (overlapping)
    with pytest.raises(ValueError, match=r"no part1 .*found: vase 0.90, nozzle 0.70, vase 0.60"):
        select_by_name(instances, "part1", classes)
    with pytest.raises(ValueError, match="no nozzle"):
        select_by_name(instances, "nozzle", classes, min_score=0.8)
    with pytest.raises(ValueError, match="expected one of"):
        select_by_name(instances, "teapot", classes)
    two = instances_from_masks(np.stack([a, b]), ["vase", "vase"], [0.9, 0.8])
    with pytest.raises(ValueError, match="2 vases .*ambiguous"):
        select_by_name(two, "vase", classes)


def _cup_scene():
    """160 x 120 depth of a level table 0.6 m under a camera looking straight down, a cup on it (a ring 7 cm
    high seen from above, its inner bottom 6 cm below the rim) and a 1 cm speck; the cup's true mask."""
    v, u = np.mgrid[0:120, 0:160].astype(float)
    depth = np.full((120, 160), 0.6)
    r = np.hypot(u - 80, v - 60)
    depth[r < 20] = 0.53  # the rim and wall, 7 cm above the table
    depth[r < 16] = 0.59  # the inner bottom, 1 cm above the table, behind the rim
    speck = (np.abs(u - 20) < 4) & (np.abs(v - 20) < 4)
    depth[speck] = 0.59
    return depth.astype(np.float32), r < 20, speck


def test_a_cups_inner_bottom_is_part_of_the_cup():
    from selgrasp.models.segmentation import select_at_pixel
    from selgrasp.types import Observation

    depth, cup, _ = _cup_scene()
    obs = Observation(np.zeros((*depth.shape, 3), np.uint8), depth, K.astype(np.float32), None)
    for pixel in ((80, 60), (80, 42)):  # the inner bottom, the rim
        selection = select_at_pixel(obs, pixel)
        assert (selection.mask & cup).sum() / (selection.mask | cup).sum() > 0.95
        assert selection.warnings == () and 0.15 < selection.extent < 0.19  # 9 cm radius


def test_a_selection_that_cannot_be_one_object_is_an_error_or_a_warning():
    from selgrasp.models.segmentation import select_at_pixel
    from selgrasp.types import Observation

    depth, _, speck = _cup_scene()
    obs = Observation(np.zeros((*depth.shape, 3), np.uint8), depth, K.astype(np.float32), None)
    with pytest.raises(ValueError, match=r"--target-pixel 20,20: the object there has \d+ pixels with depth"):
        select_at_pixel(obs, (20, 20), segmenter=GeometricSegmenter(GeometricConfig(min_pixels=10)))
    with pytest.raises(ValueError, match="more than 3 x the gripper's 0.014 m opening"):
        select_at_pixel(obs, (80, 60), max_width=0.014)
    v, u = np.mgrid[0:120, 0:160].astype(float)
    cut = np.where(np.hypot(u - 165, v - 60) < 20, 0.53, 0.6).astype(np.float32)  # a cup cut by the right border
    selection = select_at_pixel(Observation(obs.rgb, cut, obs.K, None), (155, 60))
    assert len(selection.warnings) == 1 and "image border" in selection.warnings[0]
