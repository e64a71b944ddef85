"""`selgrasp demo` end to end: the cell is rendered, the pipeline runs on it, the grasp is executed."""

import json

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")

from PIL import Image  # noqa: E402

from selgrasp.cli import main  # noqa: E402
from selgrasp.sim.demo import OUTCOMES  # noqa: E402


def test_demo_writes_its_report(tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--object", "gearbox", "--variant", "stages1-6", "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["object"] == "gearbox" and result["reason"] in OUTCOMES and isinstance(result["success"], bool)
    assert result["counts"]["candidates"] == 2000 and result["chosen"] is not None  # stages1-6 always executes
    mask = np.asarray(Image.open(out / "camera_mask.png")) > 0
    depth = np.asarray(Image.open(out / "camera_depth.png"))
    assert 1000 < mask.sum() < mask.size / 2 and np.mean(depth[mask] > 0) > 0.9  # seen, with depth (edges: noise)
    for name in ("report.html", "grasps.npz", "summary.json", "camera_rgb.png", "execution_0_before.png"):
        assert (out / name).is_file()
