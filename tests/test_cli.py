"""The console script, run as a user would."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from conftest import poses_placing_point_at

from selgrasp.cli import main


def test_check_writes_verdicts(tmp_path, capsys):
    q = np.array([[0.0, 0.0, 0.045], [0.0, 0.0, 0.16]])  # in the body; between the fingers
    np.save(tmp_path / "poses.npy", poses_placing_point_at(q))
    np.save(tmp_path / "points.npy", np.zeros((1, 3)))
    out = tmp_path / "hit.npy"
    assert main(["check", "--poses", str(tmp_path / "poses.npy"), "--points", str(tmp_path / "points.npy"),
                 "--backend", "numpy", "--out", str(out)]) == 0
    np.testing.assert_array_equal(np.load(out), [True, False])
    assert "2 grasps, 1 collide, 1 free" in capsys.readouterr().out


def test_bad_file_is_a_clear_error(tmp_path):
    np.save(tmp_path / "poses.npy", np.zeros((2, 3, 3)))
    np.save(tmp_path / "points.npy", np.zeros((1, 3)))
    run = subprocess.run([sys.executable, "-m", "selgrasp.cli", "check", "--poses", str(tmp_path / "poses.npy"),
                          "--points", str(tmp_path / "points.npy"), "--backend", "numpy"],
                         capture_output=True, text=True)
    assert run.returncode != 0 and "poses: expected shape (any, 4, 4), got (2, 3, 3)" in run.stderr
    run = subprocess.run([sys.executable, "-m", "selgrasp.cli", "check", "--poses", "missing.npy",
                          "--points", "x.npy"], capture_output=True, text=True)
    assert run.returncode == 2 and "selgrasp: error: --poses: file not found: missing.npy" in run.stderr


def test_info_lists_backends(capsys):
    assert main(["info"]) == 0
    assert "numpy" in capsys.readouterr().out


def test_help_and_argument_errors_load_no_heavy_module():
    """``selgrasp --help`` and a bad argument answer without importing JAX, Warp, trimesh, torch or MuJoCo."""
    probe = ("import sys\nfrom selgrasp.cli import main\nfor argv in (['--help'], ['plan', '--help'], ['serve', "
             "'--image-size', 'big']):\n    try:\n        main(argv)\n    except SystemExit:\n        pass\n"
             "heavy = [m for m in ('jax', 'warp', 'trimesh', 'torch', 'mujoco') if m in sys.modules]\n"
             "print('HEAVY', heavy)")
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert "HEAVY []" in run.stdout, run.stdout + run.stderr
    assert "expected WxH" in run.stderr


def test_progress_is_a_bar_on_a_terminal_and_lines_elsewhere(monkeypatch, capsys):
    import io

    from selgrasp.cli._common import progress_bar as _progress

    advance = _progress(20, "step")  # pytest's stderr is no terminal: a line per call
    advance("first")
    advance("then 10 steps", 10)  # as train-generator reports every 10th step
    assert capsys.readouterr().err == "  first\n  then 10 steps\n"

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    advance = _progress(4, "item")
    advance("item 0")
    advance("item 3", 3)
    text = terminal.getvalue()
    assert "4/4" in text and "item/s" in text and "item 3" in text


def test_headless_rendering_is_chosen_when_unset():
    """Without MUJOCO_GL the simulator picks one (EGL with an NVIDIA device, else OSMesa) before MuJoCo loads;
    a user's choice stays."""
    import os

    from selgrasp.sim import headless_gl

    probe = "import os, selgrasp.sim; print('GL', os.environ['MUJOCO_GL'])"
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env)
    assert f"GL {headless_gl()}" in run.stdout, run.stdout + run.stderr
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env | {"MUJOCO_GL": "egl"})
    assert "GL egl" in run.stdout
