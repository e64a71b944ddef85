"""Real RealSense-class frames (``../shared/real/tabletop``, not in the repository): the support plane, the
selection by pixel and a grasp, against the hand-made masks of ``benchmarks/real_tabletop``."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
FRAMES = ROOT.parent / "shared" / "real" / "tabletop"
MASKS = ROOT / "benchmarks" / "real_tabletop"
pytestmark = pytest.mark.skipif(not FRAMES.is_dir(), reason=f"needs the real RGB-D frames of ../shared/real/tabletop "
                                f"(not in the repository), absent: {FRAMES}")


@pytest.fixture(scope="module")
def frames():
    sys.path.insert(0, str(MASKS))
    import make_masks

    specs = json.loads((MASKS / "objects.json").read_text())["frames"]
    return {name: (make_masks.load_frame(name), np.asarray(Image.open(MASKS / "masks" / f"{name}.png")), spec)
            for name, spec in specs.items()}


def test_the_committed_masks_match_the_outlines(frames):
    for name, (_, labels, spec) in frames.items():
        sizes = np.bincount(labels.ravel(), minlength=len(spec["objects"]) + 1)
        assert len(sizes) == len(spec["objects"]) + 1 and np.all(sizes[1:] >= 200), name


def test_the_support_plane_is_found_on_every_frame(frames):
    from selgrasp.config import PipelineConfig
    from selgrasp.pipeline import object_cloud, scene_cloud
    from selgrasp.pipeline.support import estimate_support

    config = PipelineConfig()
    for name, (observation, labels, _) in frames.items():
        points, inliers, _ = object_cloud(observation._replace(mask=labels == 1), config)
        support = estimate_support(scene_cloud(observation, config), np.asarray(points)[np.asarray(inliers)],
                                   config.support)
        assert support.source == "estimated" and support.inlier_share > 0.3, (name, support)
        assert support.plane[3] > 0  # the camera above it


def test_selection_by_pixel_returns_the_object(frames):
    from scipy import ndimage

    from selgrasp.models.segmentation import select_at_pixel

    for name, k in (("000000", 5), ("000004", 4), ("000007", 5)):  # spam tin, pink cup, toy brick
        observation, labels, _ = frames[name]
        mask = labels == k
        v, u = np.unravel_index(np.argmax(ndimage.distance_transform_edt(mask)), mask.shape)
        selected = select_at_pixel(observation, (u, v)).mask
        assert (selected & mask).sum() / (selected | mask).sum() > 0.8, (name, k)


def test_a_lying_brick_gets_a_grasp_with_the_table_estimated(frames):
    from selgrasp.config import PipelineConfig
    from selgrasp.pipeline import run

    observation, labels, _ = frames["000007"]
    result = run(observation._replace(mask=labels == 5), PipelineConfig())
    assert result.support.source == "estimated" and result.config.grasp_generator == "antipodal+graspnet"
    assert result.chosen is not None
    pose = result.grasps.poses[result.chosen]
    assert pose[:3, 2] @ result.support.plane[:3] < 0  # from above
