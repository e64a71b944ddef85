"""`selgrasp ablation`: the summary's rates and intervals, the JSON shape, resuming, bad inputs (the cell trial
itself is stubbed here; tests/test_sim_demo.py runs real ones)."""

import json

import pytest

pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")

from selgrasp.cli import main  # noqa: E402
from selgrasp.experiments import ablation, cell_trials  # noqa: E402
from selgrasp.experiments.ablation import run_ablation, summarise  # noqa: E402


def _record(obj, seed, variant, generator="graspnet", success=False, reason="no grasp survived",
            segmentation="model", overrides=None):
    return dict(object=obj, seed=seed, variant=variant, generator=generator, segmentation=segmentation,
                success=success, reason=reason, **({"overrides": overrides} if overrides else {}))


def test_summary_rates_intervals_and_reasons():
    records = [_record("vase", 0, "full", success=True, reason="held"), _record("vase", 1, "full"),
               _record("gearbox", 0, "full", success=True, reason="held"), _record("gearbox", 1, "full"),
               _record("vase", 0, "stages1-6", reason="robot hit the printer")]
    summary = summarise(records, ("stages1-6", "full"))
    full = summary["full"]
    assert full["overall"] == 0.5 and full["trials"] == 4
    assert full["per_object"] == {"gearbox": 0.5, "vase": 0.5}
    low, high = full["overall_ci"]
    assert 0.1 < low < 0.5 < high < 0.9
    assert full["reasons"] == {"held": 2, "no grasp survived": 2}
    assert summary["stages1-6"] == dict(overall=0.0, overall_ci=summary["stages1-6"]["overall_ci"],
                                        per_object={"vase": 0.0}, per_object_ci={"vase": (0.0, pytest.approx(0.79,
                                        abs=0.01))}, trials=1, reasons={"robot hit the printer": 1})


def test_ablation_writes_the_documented_json_and_resumes(tmp_path, monkeypatch):
    calls = []

    def fake_trial(name, seed, variant, generator, segmentation, pose=None, overrides=None):
        calls.append((name, seed, variant, generator))
        success = variant == "full" and seed % 2 == 0  # the full pipeline holds on even seeds only
        return _record(name, seed, variant, generator, success, "held" if success else "no grasp survived",
                       segmentation)

    monkeypatch.setattr(cell_trials, "cell_trial", fake_trial)
    monkeypatch.setattr(cell_trials, "_warm_up", lambda: None)
    monkeypatch.setattr(ablation, "default_segmentation", lambda: "model")  # what it is with the torch extra
    out = tmp_path / "ablation"
    assert main(["ablation", "--objects", "vase,nozzle", "--trials", "2", "--out", str(out)]) == 0
    assert len(calls) == 2 * 2 * 3
    summary = json.loads((out / "ablation.json").read_text())
    assert set(summary) == {"stages1-6", "stages1-10", "full"}
    assert summary["full"]["overall"] == 0.5 and summary["full"]["per_object"] == {"nozzle": 0.5, "vase": 0.5}
    assert summary["stages1-6"]["overall"] == 0.0 and summary["full"]["trials"] == 4
    assert (out / "ablation.png").stat().st_size > 0 and len((out / "records.jsonl").read_text().splitlines()) == 12
    # a rerun with one more seed runs only the new trials; the summary covers what was asked
    calls.clear()
    by_generator = run_ablation(["vase", "nozzle"], 3, out)
    assert sorted(calls) == sorted((o, 2, v, "graspnet") for o in ("vase", "nozzle")
                                   for v in ("stages1-6", "stages1-10", "full"))
    assert by_generator["graspnet"]["full"]["trials"] == 6
    assert run_ablation(["vase"], 1, out)["graspnet"]["full"]["trials"] == 1 and len(calls) == 6
    # records made with another segmentation (the weights gone, say) are not mixed into a resumed run
    monkeypatch.setattr(ablation, "default_segmentation", lambda: "truth")
    with pytest.raises(ValueError, match="6 of its records were made with {'segmentation': 'model', 'overrides': "
                                         "None}, these trials with {'segmentation': 'truth'"):
        run_ablation(["vase", "nozzle"], 1, out)


def test_ablation_config_overrides_reach_every_trial_and_guard_the_resume(tmp_path, monkeypatch):
    seen = []

    def fake_trial(name, seed, variant, generator, segmentation, pose=None, overrides=None):
        seen.append(overrides)
        return _record(name, seed, variant, generator, True, "held", segmentation, overrides)

    monkeypatch.setattr(cell_trials, "cell_trial", fake_trial)
    monkeypatch.setattr(cell_trials, "_warm_up", lambda: None)
    (tmp_path / "wide.yaml").write_text("generator:\n  max_approach_spread: 3.1416\n")
    out = tmp_path / "wide"
    assert main(["ablation", "--objects", "vase", "--trials", "2", "--variants", "full", "--config",
                 str(tmp_path / "wide.yaml"), "--out", str(out)]) == 0
    assert seen == [{"generator": {"max_approach_spread": 3.1416}}] * 2
    records = [json.loads(line) for line in (out / "records.jsonl").read_text().splitlines()]
    assert [r["overrides"] for r in records] == seen
    assert run_ablation(["vase"], 2, out, variants=("full",), overrides=seen[0]) and len(seen) == 2  # resumed
    with pytest.raises(ValueError, match="made with .*'overrides': {'generator': {'max_approach_spread': 3.1416}}"):
        run_ablation(["vase"], 2, out, variants=("full",))  # the same folder without the overrides
    (tmp_path / "typo.yaml").write_text("generator:\n  max_approach_sprad: 3.0\n")
    with pytest.raises(SystemExit, match=r"config.generator: unknown keys \['max_approach_sprad'\]"):
        main(["ablation", "--objects", "vase", "--config", str(tmp_path / "typo.yaml"), "--out", str(tmp_path)])


def test_bad_ablation_inputs_are_named(tmp_path):
    with pytest.raises(ValueError, match="objects"):
        run_ablation(["teapot"], 1, tmp_path)
    with pytest.raises(ValueError, match="trials"):
        run_ablation(["vase"], 0, tmp_path)
    with pytest.raises(ValueError, match="variants"):
        run_ablation(["vase"], 1, tmp_path, variants=("stages1-7",))
    with pytest.raises(ValueError, match="generators"):
        run_ablation(["vase"], 1, tmp_path, generators=("contact_graspnet",))
    with pytest.raises(SystemExit, match="objects"):
        main(["ablation", "--objects", "teapot", "--out", str(tmp_path)])


def test_a_trial_that_raises_is_a_failed_record_not_the_end_of_the_run(tmp_path, monkeypatch):
    def fake_trial(name, seed, variant, generator, segmentation, pose=None, overrides=None):
        if seed == 1:
            raise ValueError("T_base_grasp: not a rigid pose")
        return _record(name, seed, variant, generator, True, "held", segmentation)

    monkeypatch.setattr(cell_trials, "cell_trial", fake_trial)
    monkeypatch.setattr(cell_trials, "_warm_up", lambda: None)
    summary = run_ablation(["vase"], 2, tmp_path, variants=("full",))["graspnet"]["full"]
    assert summary["overall"] == 0.5 and summary["reasons"] == {"held": 1, "error": 1}
    broken = [json.loads(line) for line in (tmp_path / "records.jsonl").read_text().splitlines()][1]
    assert broken["seed"] == 1 and broken["error"] == "ValueError: T_base_grasp: not a rigid pose"
