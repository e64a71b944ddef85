"""Bad inputs and faults as a user meets them (issue 42): each ends in one clear message and the right exit
code, before any work; outputs are whole or absent; run folders are locked; records and the grid cache heal."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
import threading

import numpy as np
import pytest
import trimesh
from conftest import random_poses
from hypothesis import given, settings
from hypothesis import strategies as st

import selgrasp
from selgrasp.cli import main
from selgrasp.errors import CommandError
from selgrasp.files import PLAN_FILES
from selgrasp.outputs import OutputFile, OutputFolder
from selgrasp.run_folders import RecordWriter, locked, read_records


def cli_error(argv, capsys) -> tuple[int, str]:
    """``selgrasp argv`` in this process: its exit code and what it printed on stderr (it must fail)."""
    with pytest.raises(CommandError) as raised:
        main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("selgrasp: error: ") == 1, err
    return raised.value.code, err


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    """A valid plan's input files (the bundled example scene) and its other arguments."""
    folder = tmp_path_factory.mktemp("scene")
    assert main(["example", "--out", str(folder)]) == 0
    args = ["plan", "--rgb", str(folder / "rgb.png"), "--depth", str(folder / "depth.png"), "--intrinsics",
            str(folder / "intrinsics.json"), "--depth-scale", "1000", "--mask", str(folder / "mask.png")]
    return folder, args


def with_arg(args: list[str], name: str, value: str) -> list[str]:
    args = list(args)
    args[args.index(name) + 1] = value
    return args


def test_bad_plan_inputs_are_refused_with_one_message_before_work(frame, tmp_path, capsys):
    folder, args = frame
    out = ["--out", str(tmp_path / "out")]
    truncated = tmp_path / "truncated.png"
    truncated.write_bytes((folder / "rgb.png").read_bytes()[:200])
    (tmp_path / "empty.png").write_bytes(b"")
    K = json.loads((folder / "intrinsics.json").read_text())
    half = {k: v / 2 for k, v in K.items()} if "fx" in K else {"K": (np.asarray(K["K"]) / 2).tolist()}
    if "K" in half:
        half["K"][2][2] = 1.0
    (tmp_path / "half.json").write_text(json.dumps(half))
    configs = {"bad.yaml": "perception: [1, 2\n", "fast.yaml": "perception:\n  voxel_size: fast\n",
               "seed.yaml": "seed: abc\n", "count.yaml": "generator:\n  num_candidates: '2000'\n",
               "negative.yaml": "perception:\n  voxel_size: -0.01\n", "cuda.yaml": "collision:\n  backend: cuda\n",
               "margin.yaml": "collision:\n  margin: 0.5\n"}
    for name, text in configs.items():
        (tmp_path / name).write_text(text)
    cases = [
        (with_arg(args, "--rgb", str(truncated)), "rgb: cannot decode"),
        (with_arg(args, "--depth", str(tmp_path / "empty.png")), "depth: cannot decode"),
        (with_arg(args, "--mask", str(truncated)), "mask: cannot decode"),
        (with_arg(args, "--intrinsics", str(tmp_path / "half.json")), "intrinsics of another resolution"),
        (with_arg(args, "--depth-scale", "1"), "is the depth scale right?"),
        (args + ["--config", str(tmp_path / "bad.yaml")], "bad.yaml is not valid YAML"),
        (args + ["--config", str(tmp_path / "fast.yaml")], "config.perception.voxel_size: expected a number"),
        (args + ["--config", str(tmp_path / "seed.yaml")], "config.seed: expected an integer, got 'abc'"),
        (args + ["--config", str(tmp_path / "count.yaml")], "config.generator.num_candidates: expected an integer"),
        (args + ["--config", str(tmp_path / "negative.yaml")], "config.perception.voxel_size: expected a value > 0"),
        (args + ["--config", str(tmp_path / "cuda.yaml")], "config.collision.backend: expected one of"),
        (args + ["--config", str(tmp_path / "margin.yaml")], "config.collision.margin: expected at most the gripper's"),
    ]
    for argv, message in cases:
        code, err = cli_error(argv + out, capsys)
        assert code == 2 and message in err, (argv, err)
    assert not (tmp_path / "out").exists()
    (tmp_path / "file").write_text("not a folder")
    for target, message in ((tmp_path / "file", "expected a folder, got the existing file"),
                            (tmp_path / "file" / "out", "cannot write into"),
                            (folder, "holds files no selgrasp run wrote")):
        code, err = cli_error(args + ["--out", str(target)], capsys)
        assert code == 2 and message in err, err


def test_bad_check_inputs_and_the_exit_codes_of_a_process(tmp_path, capsys):
    np.save(tmp_path / "poses.npy", np.eye(4)[None])
    far = np.zeros((3, 3))
    far[1, 0] = 1e39  # finite in float64, inf in float32
    np.save(tmp_path / "far.npy", far)
    (tmp_path / "cut.npy").write_bytes((tmp_path / "poses.npy").read_bytes()[:90])
    base = ["check", "--poses", str(tmp_path / "poses.npy"), "--backend", "numpy"]
    for argv, message in [
        (base + ["--points", str(tmp_path / "far.npy"), "--out", str(tmp_path / "v.npy")],
         "points: expected coordinates within +-10000 m"),
        (base + ["--points", str(tmp_path / "cut.npy"), "--out", str(tmp_path / "v.npy")],
         "--points: cannot read"),
        (base + ["--points", str(tmp_path / "far.npy"), "--out", str(tmp_path)], "expected a file name"),
    ]:
        code, err = cli_error(argv, capsys)
        assert code == 2 and message in err, err
    assert not (tmp_path / "v.npy").exists()
    run = subprocess.run([sys.executable, "-m", "selgrasp.cli", *base, "--points", str(tmp_path / "far.npy"),
                          "--out", str(tmp_path / "v.npy")], capture_output=True, text=True)
    assert run.returncode == 2 and "Traceback" not in run.stderr and "index (1, 0)" in run.stderr
    run = subprocess.run([sys.executable, "-m", "selgrasp.cli", "--debug", *base, "--points",
                          str(tmp_path / "far.npy"), "--out", str(tmp_path / "v.npy")], capture_output=True, text=True)
    assert run.returncode == 1 and "Traceback" in run.stderr  # --debug shows where


def test_an_output_folder_is_replaced_whole_or_not_at_all(tmp_path):
    out = tmp_path / "plan"
    with OutputFolder(out, PLAN_FILES).writing() as folder:
        (folder / "trajectory.csv").write_text("old plan")
        (folder / "summary.json").write_text('{"chosen": 3}')
    assert (out / "trajectory.csv").read_text() == "old plan"
    with pytest.raises(RuntimeError), OutputFolder(out, PLAN_FILES).writing() as folder:
        (folder / "summary.json").write_text('{"chosen": null}')
        raise RuntimeError("the run failed while writing")
    assert (out / "trajectory.csv").read_text() == "old plan"  # the failed run changed nothing
    with OutputFolder(out, PLAN_FILES).writing() as folder:  # a run that found no grasp writes no trajectory
        (folder / "summary.json").write_text('{"chosen": null}')
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
    assert [p.name for p in tmp_path.iterdir()] == ["plan"]  # no staging folder left behind
    (out / "notes.txt").write_text("the user's")
    (out / "more").mkdir()
    with pytest.raises(ValueError, match=r"holds files no selgrasp run wrote \(more, notes.txt\)"):
        OutputFolder(out, PLAN_FILES)  # never deleted
    with OutputFile(tmp_path / "v.npy").writing() as path:
        path.write_text("x")
    assert (tmp_path / "v.npy").read_text() == "x"


def test_a_locked_run_folder_refuses_a_second_run_and_frees_itself_when_its_holder_dies(tmp_path):
    from selgrasp.experiments.ablation import run_ablation

    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from selgrasp.run_folders import locked\n"
                               f"with locked({str(tmp_path)!r}, 'ablation'):\n    print('held', flush=True); "
                               "time.sleep(60)"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(ValueError, match=rf"in use by selgrasp ablation \(pid {holder.pid} on "):
            run_ablation(["part1"], 1, tmp_path)  # refused before any trial
        for argv in (["ablation", "--objects", "vase", "--trials", "1"], ["make-grasp-data", "--objects", "1"]):
            with pytest.raises(CommandError, match="in use by selgrasp ablation") as raised:
                main([*argv, "--out", str(tmp_path)])
            assert raised.value.code == 2
        assert not (tmp_path / "records.jsonl").exists()
    finally:
        holder.kill()  # as kill -9: the kernel drops the lock
        holder.wait()
    with locked(tmp_path, "test"):
        pass


def test_damaged_and_repeated_records_are_set_aside_named_and_run_again(tmp_path, caplog):
    from selgrasp.experiments.ablation import _unique, _whole_record

    log = tmp_path / "records.jsonl"
    good = {"object": "part1", "seed": 0, "variant": "full", "generator": "antipodal", "success": True,
            "reason": "held"}
    log.write_text(json.dumps(good) + "\n" + json.dumps({"object": "part1"}) + "\n" + json.dumps(good) + "\n"
                   + '{"object": "part2", "se')  # a kill mid-line
    with caplog.at_level(logging.WARNING, logger="selgrasp"):
        records = _unique(read_records(log, check=_whole_record), log)
    assert records == [good]
    text = caplog.text
    assert f"{log}:2: not a whole record (KeyError" in text and f"{log}:4: not a whole record" in text
    assert "1 records repeat a trial" in text
    assert len((tmp_path / "records.jsonl.damaged").read_text().splitlines()) == 2
    with RecordWriter(log) as writer:  # the cut line is gone: the next record gets a line of its own
        writer.write({**good, "seed": 1})
    assert [json.loads(line)["seed"] for line in log.read_text().splitlines()] == [0, 0, 1]


@pytest.fixture
def box_gripper(tmp_path, monkeypatch):
    """A small one-mesh gripper (fast grids) and a fresh cache folder."""
    monkeypatch.setenv("SELGRASP_CACHE_DIR", str(tmp_path / "cache"))
    box = trimesh.creation.box((0.02, 0.03, 0.04))
    box.apply_translation((0.0, 0.0, 0.02))

    def make(name):
        return selgrasp.GripperModel.from_mesh(box, max_width=0.01, name=name, voxel_size=0.004)

    return make


def test_a_damaged_or_unwritable_grid_cache_heals(box_gripper, tmp_path, monkeypatch, caplog):
    from selgrasp.kernels.sdf_build import build_gripper_sdf

    want = build_gripper_sdf(box_gripper("box"))
    (cached,) = (tmp_path / "cache").glob("box-*.npz")
    for damage in (b"", cached.read_bytes()[:100], b"PK\x03\x04 not a zip"):
        cached.write_bytes(damage)
        with caplog.at_level(logging.WARNING, logger="selgrasp"):
            got = build_gripper_sdf(box_gripper("box"))
        assert f"the grid cache file {cached} is damaged" in caplog.text
        np.testing.assert_array_equal(got.fixed.values, want.fixed.values)
        caplog.clear()
    (tmp_path / "blocker").write_text("a file where the cache folder would go")
    monkeypatch.setenv("SELGRASP_CACHE_DIR", str(tmp_path / "blocker" / "cache"))
    with caplog.at_level(logging.WARNING, logger="selgrasp"):
        for _ in range(2):
            got = build_gripper_sdf(box_gripper("box"))
    assert caplog.text.count("is not writable") == 1  # warned once, grids kept in memory
    np.testing.assert_array_equal(got.fixed.values, want.fixed.values)


def test_threads_building_one_new_gripper_agree(box_gripper, tmp_path):
    from selgrasp.kernels.sdf_build import build_gripper_sdf

    results, errors = [], []

    def build():
        try:
            results.append(build_gripper_sdf(box_gripper("shared")))
        except Exception as err:  # noqa: BLE001 (any failure fails the test below)
            errors.append(err)

    threads = [threading.Thread(target=build) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(results) == 4
    for r in results[1:]:
        np.testing.assert_array_equal(r.fixed.values, results[0].fixed.values)
    assert [p.name for p in (tmp_path / "cache").iterdir() if not p.name.startswith("shared-")] == []


def test_coordinates_beyond_float32_precision_are_an_error_naming_the_index():
    gripper = selgrasp.load_gripper()
    poses = random_poses(np.random.default_rng(0), 4)
    points = np.zeros((5, 3))
    points[3, 2] = 1e39
    for backend in selgrasp.available_backends():
        with pytest.raises(ValueError, match=r"points: expected coordinates .* at index \(3, 2\)"):
            selgrasp.check_collisions(poses, points, gripper, backend=backend)
    poses[2, 0, 3] = 2e4
    with pytest.raises(ValueError, match=r"poses' translations: .* at index \(2, 0\)"):
        selgrasp.check_collisions(poses, points[:3], gripper)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), G=st.sampled_from([0, 1, 5]), N=st.sampled_from([0, 1, 7, 30]),
       spread=st.floats(0.02, 0.4), fault=st.sampled_from([None, None, "nan", "inf", "huge"]))
def test_check_collisions_agrees_with_the_oracle_or_refuses(seed, G, N, spread, fault):
    """Random rigid poses, widths and clouds (empty ones too): every backend gives the float64 oracle's
    verdicts wherever no point is within 0.1 mm of the surface; a NaN, inf or float32-overflowing
    coordinate is a ValueError, never a verdict."""
    from selgrasp.kernels._collision_numpy import point_distances

    rng = np.random.default_rng(seed)
    gripper = selgrasp.load_gripper()
    poses = random_poses(rng, G, spread) if G else np.zeros((0, 4, 4))
    widths = rng.uniform(0.0, gripper.max_width, G)
    points = rng.uniform(-spread, spread, (N, 3))
    if fault and N:
        points[rng.integers(N), rng.integers(3)] = {"nan": np.nan, "inf": -np.inf, "huge": 1e39}[fault]
        for backend in selgrasp.available_backends():
            with pytest.raises(ValueError, match="points: "):
                selgrasp.check_collisions(poses, points, gripper, widths, backend=backend)
        return
    d = point_distances(gripper.sdf(), poses, widths, points) if G and N else np.ones((G, 1))
    sure = ~(np.abs(d) < 1e-4).any(axis=1)
    want = (d < 0).any(axis=1)
    for backend in selgrasp.available_backends():
        got = selgrasp.check_collisions(poses, points, gripper, widths, backend=backend)
        assert got.shape == (G,) and got.dtype == bool
        np.testing.assert_array_equal(got[sure], want[sure])


def test_penetration_cost_checks_shapes_under_jit_too():
    import jax
    import jax.numpy as jnp

    gripper = selgrasp.load_gripper()
    cost = jax.jit(lambda P, W, X: selgrasp.penetration_cost(P, X, gripper, W))
    with pytest.raises(ValueError, match=r"widths: expected .* and \(G,\), got \(3, 4, 4\), \(5, 3\) and \(2,\)"):
        cost(jnp.tile(jnp.eye(4), (3, 1, 1)), jnp.zeros(2), jnp.zeros((5, 3)))


FAKE_ABLATION = """
import sys, time
from selgrasp.experiments import ablation, cell_trials

def fake_trial(name, seed, variant, generator, segmentation, pose=None, overrides=None):
    time.sleep(float(sys.argv[2]))
    held = variant == "full" and seed % 2 == 0
    return dict(object=name, seed=seed, variant=variant, generator=generator, segmentation=segmentation,
                success=held, reason="held" if held else "no grasp survived")

cell_trials.cell_trial, cell_trials._warm_up, ablation.default_segmentation = fake_trial, lambda: None, lambda: "model"
print(ablation.run_ablation(["vase", "nozzle"], 4, sys.argv[1], variants=("full", "stages1-6")))
"""


def test_an_ablation_killed_mid_run_resumes_to_the_uninterrupted_summary(tmp_path):
    """kill -9 after a few records (the trial stubbed to take 0.1 s): the rerun adds only the missing trials, no
    record twice, and its summary equals a run never interrupted."""
    import ast
    import time

    def run(out, delay, kill_after=None):
        process = subprocess.Popen([sys.executable, "-c", FAKE_ABLATION, str(out), str(delay)],
                                   stdout=subprocess.PIPE, text=True)
        while kill_after is not None and process.poll() is None:
            log = out / "records.jsonl"
            if log.is_file() and len(log.read_text().splitlines()) >= kill_after:
                process.kill()
            time.sleep(0.02)
        stdout, _ = process.communicate()
        return ast.literal_eval(stdout.strip()) if process.returncode == 0 else None

    assert run(tmp_path / "killed", 0.1, kill_after=5) is None
    resumed = run(tmp_path / "killed", 0.0)
    records = [json.loads(line) for line in (tmp_path / "killed" / "records.jsonl").read_text().splitlines()]
    assert len(records) == 16 and len({(r["object"], r["seed"], r["variant"]) for r in records}) == 16
    assert resumed == run(tmp_path / "whole", 0.0)
