"""`selgrasp demo` end to end: the cell is rendered, the pipeline runs on it, the grasp is executed."""

import dataclasses
import json

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")

from PIL import Image  # noqa: E402

from selgrasp.cli import main  # noqa: E402
from selgrasp.sim.outcomes import DEMO_OUTCOMES as OUTCOMES  # noqa: E402


def test_demo_writes_its_report(tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--object", "gearbox", "--variant", "stages1-6", "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["object"] == "gearbox" and result["reason"] in OUTCOMES and isinstance(result["success"], bool)
    assert result["counts"]["candidates"] == 1000 and result["chosen"] is not None  # graspnet; stages1-6 executes
    mask = np.asarray(Image.open(out / "camera_mask.png")) > 0
    depth = np.asarray(Image.open(out / "camera_depth.png"))
    assert 1000 < mask.sum() < mask.size / 2 and np.mean(depth[mask] > 0) > 0.9  # seen, with depth (edges: noise)
    for name in ("report.html", "grasps.npz", "summary.json", "camera_rgb.png", "execution_0_before.png"):
        assert (out / name).is_file()


def test_the_printer_cell_runs_the_printer_weights_and_a_table_the_default_ones():
    from selgrasp.config import PipelineConfig
    from selgrasp.experiments.demo import cell_config
    from selgrasp.models.graspnet import bundled_weights, load_weights

    config = cell_config("graspnet+antipodal", (0.0, 0.0, 1.0, -0.1))
    assert config.graspnet.weights == "printer" and PipelineConfig().graspnet.weights is None
    assert bundled_weights("printer").name == "graspnet-printer.eqx" and bundled_weights().name == "graspnet.eqx"
    printer, default = load_weights("printer"), load_weights()
    assert printer is load_weights(bundled_weights("printer")) and printer is not default  # one load per file
    with pytest.raises(ValueError, match="weights: expected a file or one of"):
        bundled_weights("kitchen")


def test_a_full_cell_trial_is_a_record():
    from selgrasp.experiments.cell_trials import cell_trial
    from selgrasp.experiments.demo import RESAMPLE

    overrides = {"graspnet": {"num_candidates": 600}}  # over the demo's config (its bed plane, margins) only
    record = cell_trial("gearbox", 0, "full", pose=(0.02, -0.03, 0.5), overrides=overrides)  # placed there
    assert set(record) == {"object", "seed", "variant", "generator", "segmentation", "pose", "overrides", "success",
                           "reason", "grasp", "counts", "timings_ms", "planning_s", "views", "path_rejections"}
    assert record["pose"] == [0.02, -0.03, 0.5] and 1 <= record["views"] <= 4 and record["planning_s"] > 0
    assert record["overrides"] == overrides and record["counts"]["candidates"] in (600, 600 * RESAMPLE)
    assert record["reason"] in OUTCOMES and record["success"] == (record["reason"] == "held")
    if record["grasp"] is not None:
        T = np.asarray(record["grasp"]["T_base_grasp"])
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-5)
        assert 0 < record["grasp"]["width"] <= 0.14 and record["grasp"]["score"] > 0.8
    assert record["counts"]["grasps_reachable"] <= record["counts"]["grasps_collision_free"]
    json.dumps(record)  # records go to JSON files as they are


def test_demo_with_the_segmenter_reports_an_object_it_cannot_find(tmp_path, monkeypatch):
    pytest.importorskip("torchvision", reason="needs torchvision (the 'torch' extra)")
    from selgrasp.experiments.demo import default_segmentation
    from selgrasp.models.segmentation import maskrcnn

    weights = tmp_path / "segmenter.pt"
    maskrcnn.save_weights(maskrcnn.build_model(), weights, {})  # untrained: finds nothing scoring >= 0.5
    monkeypatch.setattr(maskrcnn, "bundled_weights", lambda: weights)
    assert default_segmentation() == "model"
    out = tmp_path / "demo"
    assert main(["demo", "--object", "vase", "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert (result["segmentation"], result["reason"], result["success"]) == ("model", "object not found", False)
    assert result["counts"] == {} and result["timings_ms"]["segmentation"] > 0
    assert not (np.asarray(Image.open(out / "camera_mask.png")) > 0).any()
    monkeypatch.setattr(maskrcnn, "bundled_weights", lambda: tmp_path / "none.pt")
    assert default_segmentation() == "truth"
    with pytest.raises(SystemExit, match="none.pt not found"):
        main(["demo", "--segmentation", "model", "--out", str(out)])


def test_a_trial_whose_object_is_never_found_keeps_the_record_shape(monkeypatch):
    from selgrasp.experiments import cell_trials as trials
    from selgrasp.experiments.demo import DemoResult

    found_nothing = DemoResult("vase", "full", False, "object not found", None, None, None, [], "model", 12.5, 0.4, 0)
    monkeypatch.setattr(trials, "run_demo", lambda *a, **k: found_nothing)
    record = trials.cell_trial("vase", 3, "full", segmentation="model")
    assert record["reason"] == "object not found" and record["timings_ms"] == {"segmentation": 12.5}
    assert record["grasp"] is None and record["counts"] == {} and record["path_rejections"] == {}
    assert record["planning_s"] == 0.4 and record["views"] == 0 and not record["success"]


def test_a_cell_trial_counts_a_turn_or_shift_in_the_hand_as_a_slip():
    from selgrasp.sim.outcomes import verdict

    assert verdict(True, 0.01, np.radians(5), True) == "held"
    assert verdict(True, 0.01, np.radians(20), True) == "slipped"
    assert verdict(True, 0.06, 0.0, True) == "slipped"
    assert verdict(True, 0.0, 0.0, False) == "not lifted out"  # still in the printer, or resting on something
    assert verdict(False, 0.0, 0.0, True) == "dropped"


def test_a_views_second_try_draws_other_and_more_candidates():
    from selgrasp.config import PipelineConfig
    from selgrasp.experiments.demo import RESAMPLE, resampled

    config = PipelineConfig(seed=4)
    again = resampled(config)
    assert again.seed == 5 and RESAMPLE > 1
    assert again.graspnet.num_candidates == RESAMPLE * config.graspnet.num_candidates
    assert again.generator.num_candidates == RESAMPLE * config.generator.num_candidates
    assert dataclasses.replace(again, seed=4, graspnet=config.graspnet, generator=config.generator) == config


def test_the_ablation_variants_try_their_best_grasp_even_one_the_arm_cannot_reach(monkeypatch):
    """Stages 1-6 and 1-10 have no stage 13 to pass over an unreachable grasp: theirs fails as "no IK solution"."""
    from selgrasp.experiments import demo

    real, tops = demo.Planner.plan, []

    def top_unreachable(self, *args, **kwargs):  # the real plan, with no IK solution for the variant's best grasp
        plan = real(self, *args, **kwargs)
        tops.append(int(demo._ranking(plan, "stages1-6")[0]))
        plan.ik_cost[tops[-1]] = np.inf
        return plan

    monkeypatch.setattr(demo.Planner, "plan", top_unreachable)
    result = demo.run_demo("gearbox", seed=0, variant="stages1-6", generator="antipodal", execute=False)
    assert (result.reason, result.chosen, len(tops)) == ("no IK solution", None, 1)  # no fallback to the next
    assert np.isfinite(result.plan.ik_cost).any()  # though other grasps were reachable
