"""selgrasp eval-generator (``experiments.eval_generator``): the metrics, the held-out objects and settings,
and the documented JSON of a run on an untrained model."""

import dataclasses

import jax
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_graspnet import TINY

from selgrasp.models.graspnet import GraspNet, save_weights


def test_wilson_interval_coverage_and_curve_area():
    from selgrasp.experiments.eval_generator import coverage, curve_area, wilson

    lo, hi = wilson(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    assert wilson(0, 10)[0] == 0.0 and wilson(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)
    T = np.tile(np.eye(4), (3, 1, 1))
    T[1, :3, 3] = [0.1, 0, 0]
    T[2, :3, :3] = Rotation.from_euler("z", np.pi / 2).as_matrix()  # 90 degrees about the approach
    flipped = T[:1].copy()
    flipped[0, :3, :3] = np.diag([-1.0, -1.0, 1.0])  # the same grasp, fingers swapped
    np.testing.assert_allclose(coverage(T, flipped, 0.02, np.radians(30), 0.2), [1 / 3])
    np.testing.assert_allclose(coverage(T, T, 0.02, np.radians(30), 0.2), [1 / 3, 2 / 3, 1.0])
    assert curve_area([True, True, True], [1 / 3, 2 / 3, 1.0]) == pytest.approx(1.0)
    assert curve_area([True, False], [0.5, 0.5]) == pytest.approx(0.5)


def test_held_out_objects_take_every_kind_in_turn_and_the_settings_are_checked():
    from selgrasp.experiments.eval_generator import EVAL_KINDS, EvalConfig, _scene, held_out_objects
    from selgrasp.sim.cell import SHELF, TOTE

    objects = held_out_objects(len(EVAL_KINDS) + 1, 900_000)
    assert list(objects)[:2] == ["box_900000", "cylinder_900001"] and list(objects)[-1] == "box_900015"
    extents = [np.ptp(o.mesh.vertices, axis=0).max() for o in objects.values()]
    assert 0.04 / np.sqrt(3) < min(extents) and max(extents) < 0.12 * np.sqrt(3)  # 4-12 cm as built, then turned
    np.testing.assert_allclose(held_out_objects(1, 900_000)["box_900000"].mesh.vertices,
                               objects["box_900000"].mesh.vertices)  # the same seed, the same shape
    with pytest.raises(ValueError, match="setting"):
        EvalConfig(setting="attic")
    box = held_out_objects(1, 900_000)["box_900000"]
    cell, _, T_world_object, T_wc = _scene(box, 900_000, EvalConfig(setting="bin"), None)
    assert cell.printer == TOTE and np.all(np.abs(T_world_object[:2, 3]) < TOTE.bed_side / 2)
    assert np.degrees(np.arcsin(-T_wc[2, 2])) > 45  # looking down over the walls
    cell, _, T_world_object, T_wc = _scene(box, 900_000, EvalConfig(setting="shelf"), None)
    assert cell.printer == SHELF and np.all(np.abs(T_world_object[:2, 3]) < SHELF.bed_side / 2)
    assert T_wc[0, 3] < T_world_object[0, 3] and T_wc[2, 3] < SHELF.bed_top + SHELF.shelf_height  # in at the front
    with pytest.raises(ValueError, match="clutter"):
        EvalConfig(setting="table", clutter=(3, 1))


@pytest.mark.slow
def test_eval_generator_on_a_table_gives_every_metric_to_a_model_that_sees_the_scene(tmp_path):
    pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")
    import json

    from selgrasp.cli import main

    weights = save_weights(GraspNet(dataclasses.replace(TINY, scene_points=32), jax.random.key(0)),
                           tmp_path / "w.eqx", dict(note="untrained"))
    out = tmp_path / "eval"
    assert main(["eval-generator", "--procedural", "1", "--setting", "table", "--trials", "1", "--tested", "3",
                 "--known-grasps", "40", "--weights", str(weights), "--generators", "graspnet,antipodal",
                 "--out", str(out)]) == 0
    summary = json.loads((out / "eval.json").read_text())
    for per_object in summary.values():
        m = per_object["box_900000"]
        assert 0 <= m["between"] <= 1 and 0 <= m["collision_free"] <= 1 and m["trials"] <= 3


@pytest.mark.slow
def test_eval_generator_writes_the_documented_json(tmp_path, gripper):
    pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")
    import json

    from selgrasp.cli import main
    from selgrasp.sim.objects import object_file

    weights = save_weights(GraspNet(TINY, jax.random.key(0)), tmp_path / "w.eqx", dict(note="untrained"))
    out = tmp_path / "eval"
    assert main(["eval-generator", "--objects", str(object_file("vase")), "--trials", "1", "--tested", "3",
                 "--known-grasps", "40", "--weights", str(weights), "--out", str(out)]) == 0
    summary = json.loads((out / "eval.json").read_text())
    assert set(summary) == {"graspnet", "graspnet_refined", "antipodal"}
    for per_object in summary.values():
        m = per_object["vase"]
        assert {"top1", "top10", "coverage_auc", "trials"} <= set(m) and 0 <= m["top1"] <= 1
        assert m["trials"] <= 3
    assert (out / "top1.png").is_file() and (out / "success_coverage.png").is_file()
