"""The synthetic segmentation dataset: COCO structure, exact RLE masks, boxes, the 80/20 split."""

import json

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")

from PIL import Image  # noqa: E402

from selgrasp.experiments.dataset import write_dataset  # noqa: E402
from selgrasp.models.segmentation.coco import decode_rle, rle  # noqa: E402
from selgrasp.sim.camera import Intrinsics  # noqa: E402


def test_rle_round_trip():
    rng = np.random.default_rng(0)
    for shape in ((1, 1), (7, 5), (48, 64)):
        mask = rng.random(shape) > 0.6
        encoded = rle(mask)
        assert sum(encoded["counts"]) == mask.size
        np.testing.assert_array_equal(decode_rle(encoded), mask)
    assert rle(np.ones((2, 2), bool))["counts"] == [0, 4]  # COCO: the first run counts zeros


def test_dataset_is_valid_coco(tmp_path):
    small = Intrinsics(width=160, height=120, fx=154.1, fy=154.0, cx=77.6, cy=59.2)
    paths = write_dataset(tmp_path, per_object=2, seed=1, intrinsics=small)
    train, val = (json.loads(paths[s].read_text()) for s in ("train", "val"))
    assert len(train["images"]) + len(val["images"]) >= 10
    assert abs(len(val["images"]) - 0.2 * (len(train["images"]) + len(val["images"]))) <= 1
    assert not {im["id"] for im in train["images"]} & {im["id"] for im in val["images"]}
    assert [c["name"] for c in train["categories"]][:2] == ["bar_clamp", "gearbox"]
    assert (train["info"]["seed"], train["info"]["per_object"], train["info"]["split"], val["info"]["split"]) == (
        1, 2, "train", "val")
    for coco in (train, val):
        for image, annotation in zip(coco["images"], coco["annotations"], strict=True):
            assert annotation["image_id"] == image["id"]
            rgb = np.asarray(Image.open(tmp_path / image["file_name"]))
            assert rgb.shape == (120, 160, 3)
            mask = decode_rle(annotation["segmentation"])
            assert mask.sum() == annotation["area"] > 0
            x, y, w, h = annotation["bbox"]
            rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
            assert (x, y, w, h) == (cols[0], rows[0], cols[-1] - cols[0] + 1, rows[-1] - rows[0] + 1)


def test_workers_give_the_same_dataset_and_a_test_set_is_all_val(tmp_path):
    small = Intrinsics(width=160, height=120, fx=154.1, fy=154.0, cx=77.6, cy=59.2)
    one = write_dataset(tmp_path / "one", per_object=1, seed=3, intrinsics=small, val_fraction=1.0)
    two = write_dataset(tmp_path / "two", per_object=1, seed=3, intrinsics=small, val_fraction=1.0, workers=2)
    assert json.loads(one["val"].read_text()) == json.loads(two["val"].read_text())
    assert json.loads(one["train"].read_text())["images"] == []
    for image in json.loads(one["val"].read_text())["images"]:
        np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "one" / image["file_name"])),
                                      np.asarray(Image.open(tmp_path / "two" / image["file_name"])))
    with pytest.raises(ValueError, match="val_fraction"):
        write_dataset(tmp_path / "bad", per_object=1, val_fraction=1.5)


def test_cameras_look_at_the_object_from_the_front_upright_and_upside_down():
    from selgrasp.experiments.dataset import _camera_pose

    rng, centre = np.random.default_rng(0), np.array([0.1, 0.0, 0.2])
    poses = np.stack([_camera_pose(centre, rng) for _ in range(400)])
    to_object = centre - poses[:, :3, 3]
    distance = np.linalg.norm(to_object, axis=1)
    np.testing.assert_allclose(np.einsum("ki,ki->k", poses[:, :3, 2], to_object / distance[:, None]), 1.0, atol=1e-9)
    assert 0.3 <= distance.min() and distance.max() <= 0.5 and np.all(poses[:, 0, 3] < centre[0])  # the open front
    upside_down = poses[:, 2, 1] > 0  # the image's +y (down) points up in the world
    assert 0.4 < upside_down.mean() < 0.6
