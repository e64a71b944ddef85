"""A user's gripper from a YAML / JSON file: units checked, axis converted, usable by `selgrasp plan`."""

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import trimesh

from selgrasp.cli import main
from selgrasp.robot.gripper_file import load_gripper_file
from selgrasp.robot.grippers import load_gripper

EXAMPLE = Path(str(resources.files("selgrasp") / "assets" / "example"))


def _hand(tmp_path, scale: float, closing_axis: str = "x"):
    """A parallel hand like a Franka's: 20 x 6 cm body, 12 x 20 x 54 mm fingers (``scale`` units per m);
    with ``closing_axis`` y, the meshes close along y."""
    body = trimesh.creation.box((0.2, 0.06, 0.0584))
    body.apply_translation([0, 0, 0.0292])
    finger = trimesh.creation.box((0.012, 0.02, 0.054))
    finger.apply_translation([0.006, 0, 0])
    for mesh in (body, finger):
        if closing_axis == "y":
            mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 0, 1]))  # x -> y
        mesh.apply_scale(scale)
    body.export(tmp_path / "body.stl")
    finger.export(tmp_path / "finger.stl")


def test_a_file_in_millimetres_with_y_closing_gives_the_hand_in_metres(tmp_path):
    _hand(tmp_path, 1000.0, "y")
    (tmp_path / "hand.yaml").write_text("name: my_hand\nunits: mm\nclosing_axis: y\nbody: body.stl\n"
                                        "finger: finger.stl\nmax_width: 80\ntcp_depth: 103.4\nfinger_z: 85.4\n")
    hand = load_gripper(str(tmp_path / "hand.yaml"))
    assert hand.name == "my_hand" and hand.max_width == pytest.approx(0.08) and hand.tcp_depth == pytest.approx(0.1034)
    np.testing.assert_allclose(hand.fixed_parts[0].extents, [0.2, 0.06, 0.0584], atol=1e-6)  # closes along x now
    np.testing.assert_allclose(hand.finger_offset(np.array([0.05])), [[0.025, 0.0, 0.0854]], atol=1e-9)
    franka = load_gripper("franka_panda")
    parts = [p.bounds for p in hand.collision_parts(0.05)]
    np.testing.assert_allclose(parts, [p.bounds for p in franka.collision_parts(0.05)], atol=1e-6)


def test_a_mesh_in_the_wrong_units_is_an_error_naming_them(tmp_path):
    _hand(tmp_path, 1000.0)
    (tmp_path / "hand.json").write_text(json.dumps({"body": "body.stl", "finger": "finger.stl", "max_width": 0.08,
                                                    "tcp_depth": 0.1034, "finger_z": 0.0854}))
    with pytest.raises(ValueError, match="millimetres"):
        load_gripper_file(tmp_path / "hand.json")
    (tmp_path / "bad.yaml").write_text("mesh: body.stl\nmax_width: 0.08\nfingers: 2\n")
    with pytest.raises(ValueError, match=r"unknown keys \['fingers'\]"):
        load_gripper_file(tmp_path / "bad.yaml")
    (tmp_path / "both.yaml").write_text("mesh: body.stl\nbody: body.stl\nmax_width: 0.08\ntcp_depth: 0.1\n")
    with pytest.raises(ValueError, match="either mesh"):
        load_gripper_file(tmp_path / "both.yaml")
    (tmp_path / "nowidth.yaml").write_text("units: mm\nmesh: body.stl\n")
    with pytest.raises(ValueError, match="max_width is missing"):
        load_gripper_file(tmp_path / "nowidth.yaml")
    with pytest.raises(ValueError, match="gripper: expected one of"):
        load_gripper("my_hand")


def test_plan_uses_a_gripper_file(tmp_path, capsys):
    _hand(tmp_path, 1.0)
    (tmp_path / "hand.yaml").write_text("body: body.stl\nfinger: finger.stl\nmax_width: 0.08\ntcp_depth: 0.1034\n"
                                        "finger_z: [[0.0, 0.0854], [0.08, 0.0854]]\n")
    args = ["plan", "--rgb", str(EXAMPLE / "rgb.png"), "--depth", str(EXAMPLE / "depth.png"), "--depth-scale",
            "1000", "--intrinsics", str(EXAMPLE / "intrinsics.json"), "--mask", str(EXAMPLE / "mask.png"),
            "--gripper", str(tmp_path / "hand.yaml"), "--out", str(tmp_path / "out")]
    assert main(args) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["config"]["gripper"] == str(tmp_path / "hand.yaml")
    with np.load(tmp_path / "out" / "grasps.npz") as g:
        assert g["widths"].max() <= 0.08 + 1e-6
    assert summary["chosen"] is not None and summary["chosen"]["width"] <= 0.08
    with pytest.raises(SystemExit, match="gripper: file not found"):
        main([*args[:-4], "--gripper", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "x")])
