"""The support plane (stage 8): estimated from the scene, given by the user, or none (and why)."""

import dataclasses
import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from selgrasp.cli import main
from selgrasp.config import CollisionConfig, PipelineConfig, SupportConfig
from selgrasp.pipeline import load_observation, run
from selgrasp.pipeline.support import estimate_support

EXAMPLE = Path(str(resources.files("selgrasp") / "assets" / "example"))


def _tilted_table(tilt_deg: float, hidden: float, rng):
    """A table plane 0.8 m in front of a camera tilted by ``tilt_deg``, a 6 cm box standing on it, and the
    share ``hidden`` of the table around the box missing (occluded by other objects). Camera frame, metres."""
    a = np.radians(tilt_deg)
    normal = np.array([0.0, -np.cos(a), -np.sin(a)])  # towards the camera (up in the image, back to the lens)
    e1 = np.array([1.0, 0.0, 0.0])
    e2 = np.cross(normal, e1)
    origin = np.array([0.0, 0.1, 0.8])
    uv = rng.uniform(-0.3, 0.3, (20000, 2))
    uv = uv[(np.abs(uv[:, 0]) > 0.3 * hidden) | (uv[:, 1] > 0)]  # a block of the table hidden
    table = origin + uv[:, :1] * e1 + uv[:, 1:] * e2 + rng.normal(0, 0.002, (len(uv), 1)) * normal
    box = rng.uniform(-0.03, 0.03, (3000, 3)) * [1, 1, 1]
    box = origin + box[:, :1] * e1 + box[:, 1:2] * e2 + (box[:, 2:] + 0.032) * normal
    return np.concatenate([table, box]), box, np.append(normal, -normal @ origin)


@pytest.mark.parametrize("tilt, hidden", [(30.0, 0.0), (70.0, 0.6), (10.0, 0.9)])
def test_the_plane_under_the_object_is_found_whatever_the_tilt_and_occlusion(tilt, hidden):
    scene, box, truth = _tilted_table(tilt, hidden, np.random.default_rng(0))
    support = estimate_support(scene, box, SupportConfig())
    assert support.source == "estimated" and support.reason == ""
    assert support.plane[3] > 0  # the camera on the free side
    assert np.degrees(np.arccos(abs(support.plane[:3] @ truth[:3]))) < 1.0
    assert abs(support.plane[3] - truth[3]) < 0.003 and support.inlier_share > 0.5


def test_a_scene_without_a_plane_has_none_and_says_why():
    rng = np.random.default_rng(1)
    blob = rng.normal(0, 0.05, (20000, 3)) + [0, 0, 0.8]  # no flat surface anywhere
    support = estimate_support(blob, blob[:500], SupportConfig())
    assert support.plane is None and support.source == "none" and "holds" in support.reason
    few = estimate_support(blob[:100], blob[:10], SupportConfig())
    assert few.plane is None and "min_inliers" in few.reason


def test_a_plane_the_object_hangs_below_is_not_its_support():
    rng = np.random.default_rng(2)
    scene, box, truth = _tilted_table(30.0, 0.0, rng)
    lowered = box - 0.1 * truth[:3]  # the "object" 10 cm under the table: the table cannot hold it
    support = estimate_support(scene, lowered, SupportConfig())
    assert support.plane is None or abs(support.plane[3] - truth[3]) > 0.01


def _observation():
    return load_observation(EXAMPLE / "rgb.png", EXAMPLE / "depth.png", EXAMPLE / "intrinsics.json", 1000.0,
                            EXAMPLE / "mask.png")


def test_the_pipeline_estimates_the_table_and_keeps_the_hand_above_it():
    obs = _observation()
    result = run(obs, PipelineConfig(grasp_generator="antipodal"))
    assert result.support.source == "estimated" and result.support.plane[3] > 0
    assert result.chosen is not None
    off = dataclasses.replace(PipelineConfig(grasp_generator="antipodal"), support=SupportConfig(estimate=False))
    assert run(obs, off).support.source == "none"


def test_a_given_plane_facing_away_from_the_camera_is_an_error_naming_the_fix():
    obs = _observation()
    result = run(obs, PipelineConfig(grasp_generator="antipodal"))
    flipped = tuple(float(v) for v in -result.support.plane)
    with pytest.raises(ValueError, match="negate all four numbers"):
        run(obs, PipelineConfig(grasp_generator="antipodal", collision=CollisionConfig(plane=flipped)))


def test_cli_plane_auto_none_and_file(tmp_path, capsys):
    args = ["plan", "--rgb", str(EXAMPLE / "rgb.png"), "--depth", str(EXAMPLE / "depth.png"), "--depth-scale",
            "1000", "--intrinsics", str(EXAMPLE / "intrinsics.json"), "--mask", str(EXAMPLE / "mask.png")]
    assert main([*args, "--out", str(tmp_path / "auto")]) == 0
    auto = json.loads((tmp_path / "auto" / "summary.json").read_text())["support"]
    assert auto["source"] == "estimated" and auto["inlier_share"] > 0.3
    assert main([*args, "--plane", "none", "--out", str(tmp_path / "none")]) == 0
    assert json.loads((tmp_path / "none" / "summary.json").read_text())["support"]["source"] == "none"
    (tmp_path / "plane.json").write_text(json.dumps({"plane": [2 * v for v in auto["plane"]], "frame": "camera"}))
    assert main([*args, "--plane", str(tmp_path / "plane.json"), "--out", str(tmp_path / "file")]) == 0
    given = json.loads((tmp_path / "file" / "summary.json").read_text())["support"]
    assert given["source"] == "given"
    np.testing.assert_allclose(given["plane"], auto["plane"], atol=1e-5)  # normalised
    (tmp_path / "bad.json").write_text("[0, 0, 1]")
    with pytest.raises(SystemExit, match="--plane: .* four numbers"):
        main([*args, "--plane", str(tmp_path / "bad.json"), "--out", str(tmp_path / "bad")])
    with pytest.raises(SystemExit, match="--plane: expected auto, none or a JSON file"):
        main([*args, "--plane", "table", "--out", str(tmp_path / "bad")])
    (tmp_path / "away.json").write_text(json.dumps([-v for v in auto["plane"]]))
    with pytest.raises(SystemExit, match="camera lies below the plane"):
        main([*args, "--plane", str(tmp_path / "away.json"), "--out", str(tmp_path / "away")])
