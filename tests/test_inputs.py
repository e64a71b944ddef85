"""Observations from files: the accepted forms and every bad input of the issue's item 1."""

import json
import logging

import numpy as np
import pytest
from PIL import Image

from selgrasp.config import CollisionConfig, PipelineConfig
from selgrasp.pipeline.inputs import load_intrinsics, load_observation

K = [[616.4, 0.0, 310.3], [0.0, 616.2, 236.6], [0.0, 0.0, 1.0]]


@pytest.fixture
def files(tmp_path):
    rgb = np.zeros((48, 64, 3), np.uint8)
    depth = np.full((48, 64), 500, np.uint16)  # 0.5 m at depth_scale 1000
    depth[:4] = 0
    mask = np.zeros((48, 64), np.uint8)
    mask[20:30, 20:30] = 255
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    Image.fromarray(depth).save(tmp_path / "depth.png")
    Image.fromarray(mask).save(tmp_path / "mask.png")
    small_K = [[61.6, 0, 31.0], [0, 61.6, 23.6], [0, 0, 1]]
    (tmp_path / "K.json").write_text(json.dumps({"K": small_K}))
    return tmp_path


def test_a_valid_observation(files):
    obs = load_observation(files / "rgb.png", files / "depth.png", files / "K.json", 1000, files / "mask.png")
    assert obs.rgb.shape == (48, 64, 3) and obs.rgb.dtype == np.uint8
    assert obs.depth.dtype == np.float32 and np.isclose(obs.depth.max(), 0.5) and obs.depth[0, 0] == 0
    assert obs.mask.sum() == 100 and obs.K.shape == (3, 3)


def test_the_three_intrinsics_forms_agree(tmp_path):
    forms = {"K": {"K": K}, "fxfy": {"fx": 616.4, "fy": 616.2, "cx": 310.3, "cy": 236.6},
             "open3d": {"width": 640, "height": 480, "intrinsic_matrix": np.asarray(K).T.reshape(-1).tolist()}}
    for name, data in forms.items():
        (tmp_path / f"{name}.json").write_text(json.dumps(data))
        np.testing.assert_allclose(load_intrinsics(tmp_path / f"{name}.json", (480, 640)), K)


def test_float_depth_npy(files):
    np.save(files / "depth.npy", np.full((48, 64), 0.5, np.float32))
    obs = load_observation(files / "rgb.png", files / "depth.npy", files / "K.json", 1.0, files / "mask.png")
    assert np.isclose(obs.depth.mean(), 0.5)
    with pytest.raises(ValueError, match="depth_scale.*expected 1"):
        load_observation(files / "rgb.png", files / "depth.npy", files / "K.json", 1000, files / "mask.png")


@pytest.mark.parametrize("case,match", [
    ("missing", "rgb: file not found"),
    ("size", "sizes differ"),
    ("focal", "implausible"),
    ("principal", "from its centre; intrinsics of another resolution"),
    ("keys", "must hold"),
    ("depth8", "8-bit"),
    ("scale", "depth_scale: expected a positive"),
    ("empty_mask", "is empty"),
    ("mask_no_depth", "has valid depth"),
    ("mask_size", "mask.*the depth is"),
    ("negative", "negative"),
])
def test_bad_inputs_name_the_file_and_value(files, case, match):
    rgb, depth, intr, scale, mask = files / "rgb.png", files / "depth.png", files / "K.json", 1000.0, files / "mask.png"
    if case == "missing":
        rgb = files / "nope.png"
    elif case == "size":
        Image.fromarray(np.zeros((40, 64, 3), np.uint8)).save(files / "rgb.png")
    elif case == "focal":
        intr.write_text(json.dumps({"fx": 5000.0, "fy": 5000.0, "cx": 32, "cy": 24}))
    elif case == "principal":
        intr.write_text(json.dumps({"fx": 60.0, "fy": 60.0, "cx": 320, "cy": 240}))
    elif case == "keys":
        intr.write_text(json.dumps({"focal": 1}))
    elif case == "depth8":
        Image.fromarray(np.full((48, 64), 50, np.uint8)).save(files / "depth.png")
    elif case == "scale":
        scale = -1.0
    elif case == "empty_mask":
        Image.fromarray(np.zeros((48, 64), np.uint8)).save(files / "mask.png")
    elif case == "mask_no_depth":
        m = np.zeros((48, 64), np.uint8)
        m[:4] = 255  # the rows without depth
        Image.fromarray(m).save(files / "mask.png")
    elif case == "mask_size":
        Image.fromarray(np.full((10, 10), 255, np.uint8)).save(files / "mask.png")
    elif case == "negative":
        depth = files / "d.npy"
        np.save(depth, np.full((48, 64), -0.5, np.float32))
        scale = 1.0
    with pytest.raises((ValueError, FileNotFoundError), match=match):
        load_observation(rgb, depth, intr, scale, mask)


def test_implausible_depth_scale_is_an_error_unless_forced(files, caplog):
    with pytest.raises(ValueError, match=r"500.000 m with depth_scale 1, .* depth scale right\? .*; --force"):
        load_observation(files / "rgb.png", files / "depth.png", files / "K.json", 1.0, files / "mask.png")
    with caplog.at_level(logging.WARNING, logger="selgrasp"):
        load_observation(files / "rgb.png", files / "depth.png", files / "K.json", 1.0, files / "mask.png", force=True)
    assert "depth scale right" in caplog.text and "500.000 m" in caplog.text


def test_config_yaml_round_trip_and_unknown_keys(tmp_path):
    config = PipelineConfig(seed=7)
    config.to_yaml(tmp_path / "c.yaml")
    assert PipelineConfig.from_yaml(tmp_path / "c.yaml") == config
    (tmp_path / "bad.yaml").write_text("filters:\n  min_scor: 0.5\n")
    with pytest.raises(ValueError, match=r"config.filters: unknown keys \['min_scor'\]"):
        PipelineConfig.from_yaml(tmp_path / "bad.yaml")


def test_config_fields_left_out_keep_the_base_values():
    base = PipelineConfig(seed=3, grasp_generator="antipodal",
                          collision=CollisionConfig(plane=(0.0, 0.0, 1.0, -0.1), margin=0.004))
    config = PipelineConfig.from_dict({"generator": {"max_approach_spread": 3.0}, "collision": {"margin": 0.0}},
                                      base)
    assert config.generator.max_approach_spread == 3.0 and config.collision.margin == 0.0
    assert config.generator.friction == base.generator.friction and config.seed == 3
    assert config.collision.plane == (0.0, 0.0, 1.0, -0.1) and config.grasp_generator == "antipodal"
    assert PipelineConfig.from_dict({"seed": 5}).collision == PipelineConfig().collision  # default base
