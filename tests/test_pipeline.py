"""End to end: `selgrasp plan` on the bundled ray-cast scene, its outputs checked against independent code."""

import csv
import dataclasses
import importlib.util
import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import selgrasp
from selgrasp.cli import main
from selgrasp.config import SupportConfig
from selgrasp.robot import ur5
from selgrasp.robot.mount import HandEyeMount
from selgrasp.sim.synthetic import write_example

EXAMPLE = Path(str(resources.files("selgrasp") / "assets" / "example"))


def plan_args(out, *extra, example=EXAMPLE):
    return ["plan", "--rgb", str(example / "rgb.png"), "--depth", str(example / "depth.png"), "--depth-scale",
            "1000", "--intrinsics", str(example / "intrinsics.json"), "--mask", str(example / "mask.png"),
            "--out", str(out), *extra]


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan")
    assert main(plan_args(out, "--joints", str(EXAMPLE / "joints.json"), "--config",
                          str(EXAMPLE / "config.yaml"))) == 0
    return out


def test_plan_writes_every_output(planned):
    names = {"grasps.npz", "object_points.npy", "scene_points.npy", "summary.json", "trajectory.csv",
             "report.html", "overlay.png", "funnel.png"}
    assert names <= {p.name for p in planned.iterdir()}
    with np.load(planned / "grasps.npz") as g:
        G = len(g["poses"])
        assert g["poses"].shape == (G, 4, 4) and G == 1000  # "auto", a robot pose: the learned one planned alone
        for key in ("widths", "scores", "collision_free", "ik_ok"):
            assert g[key].shape == (G,)
    assert json.loads((planned / "summary.json").read_text())["config"]["grasp_generator"] == "graspnet+antipodal"
    html = (planned / "report.html").read_text()
    assert "<canvas" in html and "data:image/png;base64," in html and "http" not in html.split("<script>")[1]


def test_funnel_is_monotone_and_the_chosen_grasp_is_collision_free(planned):
    summary = json.loads((planned / "summary.json").read_text())
    c = summary["counts"]
    funnel = [c["candidates"], c["grasps_generated"], c["grasps_score"], c["grasps_orientation"],
              c["grasps_collision_free"], c["grasps_reachable"]]
    assert funnel == sorted(funnel, reverse=True) and funnel[-1] > 0
    chosen = summary["chosen"]
    assert chosen["score"] > 0.8
    scene = np.load(planned / "scene_points.npy")
    gripper = selgrasp.load_gripper()
    T = np.asarray(chosen["T_camera_grasp"])
    assert not selgrasp.check_collisions(T[None], scene, gripper, [chosen["width"]], backend="numpy")[0]
    T_base = np.asarray(chosen["T_base_grasp"])  # the table (z = 0 in the base frame) is below every vertex
    vertices = np.concatenate([p.vertices for p in gripper.collision_parts(chosen["width"])])
    assert (vertices @ T_base[:3, :3].T + T_base[:3, 3])[:, 2].min() > 0


def test_trajectory_starts_at_the_joints_and_reaches_the_grasp(planned):
    summary = json.loads((planned / "summary.json").read_text())
    rows = list(csv.reader((planned / "trajectory.csv").open()))
    assert rows[0] == ["t_s", "q1_rad", "q2_rad", "q3_rad", "q4_rad", "q5_rad", "q6_rad"]
    data = np.array(rows[1:], dtype=float)
    assert np.all(np.diff(data[:, 0]) <= 1 / 125 + 1e-6)
    q_now = np.asarray(json.loads((EXAMPLE / "joints.json").read_text())["q"])
    np.testing.assert_allclose(data[0, 1:], q_now, atol=1e-6)
    q_pre, q_grasp, q_lift = np.asarray(summary["chosen"]["joints_pregrasp_grasp_lift"])
    np.testing.assert_allclose(data[-1, 1:], q_lift, atol=1e-6)
    T_base_grasp = np.asarray(summary["chosen"]["T_base_grasp"])
    T_reached = np.asarray(ur5.fk(q_grasp), np.float64) @ HandEyeMount().T_flange_gripper
    np.testing.assert_allclose(T_reached[:3, 3], T_base_grasp[:3, 3], atol=1e-3)
    np.testing.assert_allclose(T_reached[:3, :3], T_base_grasp[:3, :3], atol=2e-3)
    assert np.all(np.abs(np.diff(data[:, 1:], axis=0)) * 125 <= np.pi * 1.001)  # the velocity limit


def test_camera_pose_input_and_an_empty_answer(tmp_path, capsys):
    (tmp_path / "strict.yaml").write_text("filters:\n  min_score: 1.0\n")
    assert main(plan_args(tmp_path / "a", "--camera-pose", str(EXAMPLE / "camera_pose.json"), "--config",
                          str(tmp_path / "strict.yaml"), "--backend", "jax")) == 0
    out = capsys.readouterr().out
    assert "no grasp survived" in out and "candidates from graspnet" in out  # "auto" with a pose: the learned one
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["chosen"] is None and summary["counts"]["grasps_score"] == 0
    assert not (tmp_path / "a" / "trajectory.csv").exists()


def test_the_target_can_be_a_pixel_instead_of_a_mask(tmp_path, capsys):
    """--target-pixel: the weight-free segmenter's instance there is the example's object."""
    (tmp_path / "strict.yaml").write_text("filters:\n  min_score: 1.0\n")
    args = [a for a in plan_args(tmp_path / "a", "--config", str(tmp_path / "strict.yaml")) if "mask" not in a]
    assert main([*args, "--target-pixel", "310,207"]) == 0
    printed = capsys.readouterr()
    assert "the one at (310, 207) has" in printed.err
    assert "candidates from antipodal" in printed.out  # "auto" without a pose or plane: the weight-free sampler
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["counts"]["object_points"] == 2048
    with pytest.raises(SystemExit, match="--target-pixel: expected u,v"):
        main([*args, "--target-pixel", "310"])
    with pytest.raises(SystemExit):  # a mask and a pixel
        main(plan_args(tmp_path / "b", "--target-pixel", "310,207"))
    expected = "missing.pt not found" if importlib.util.find_spec("torchvision") else "needs the torch extra"
    with pytest.raises(SystemExit, match=expected):  # by name: needs the torch extra and trained weights
        main([*args, "--target", "vase", "--segmenter-weights", str(tmp_path / "missing.pt")])


def test_plan_rejects_both_robot_poses_and_bad_files(tmp_path):
    with pytest.raises(SystemExit):
        main(plan_args(tmp_path / "out", "--joints", "q.json", "--camera-pose", "T.json"))
    (tmp_path / "q.json").write_text(json.dumps({"q": [0, 1, 2]}))
    with pytest.raises(SystemExit, match=r"--joints .*expected \(6,\)"):
        main(plan_args(tmp_path / "out", "--joints", str(tmp_path / "q.json")))


def test_the_bundled_example_is_what_the_generator_makes(tmp_path):
    paths = write_example(tmp_path)
    for name in ("rgb", "depth", "mask"):  # Open3D's ray casts differ in the last bit between processors:
        ours, bundled = (np.asarray(Image.open(p), np.int64) for p in (paths[name], EXAMPLE / f"{name}.png"))
        differ = np.any(ours != bundled, axis=-1) if ours.ndim == 3 else ours != bundled
        assert ours.shape == bundled.shape and differ.mean() < 1e-4  # a few pixels, on an edge or 1 mm off
        if name == "depth":
            assert np.abs(ours - bundled).max() <= 1
    for name in ("intrinsics", "joints", "camera_pose"):
        assert json.loads(paths[name].read_text()) == json.loads((EXAMPLE / f"{name}.json").read_text())


def test_run_checks_a_hand_made_observation():
    depth = np.full((4, 5), 0.5, np.float32)
    rgb = np.zeros((4, 5, 3), np.uint8)
    K = np.eye(3, dtype=np.float32)
    with pytest.raises(ValueError, match="observation.mask"):
        selgrasp.plan(selgrasp.Observation(rgb, depth, K, None))
    with pytest.raises(ValueError, match="must share"):
        selgrasp.plan(selgrasp.Observation(rgb, depth, K, np.ones((3, 5), bool)))
    with pytest.raises(ValueError, match="observation.depth"):
        selgrasp.plan(selgrasp.Observation(rgb, depth.astype(np.uint16), K, np.ones((4, 5), bool)))


def test_the_wrist_cameras_view_of_its_own_gripper_is_dropped():
    from selgrasp.config import PipelineConfig
    from selgrasp.pipeline.perception import _downsample

    gripper = selgrasp.load_gripper()
    T_camera_gripper = HandEyeMount().T_camera_gripper
    finger_tip = (T_camera_gripper @ np.array([gripper.max_width / 2 + 0.003, 0.0, 0.18, 1.0]))[:3]  # in a pad
    scene = np.array([finger_tip, [0.0, 0.0, 0.5], [0.05, 0.02, 0.4]], np.float32)
    kept = _downsample(scene, np.ones(3, bool), PipelineConfig(), gripper, T_camera_gripper)
    assert len(kept) == 2 and not np.any(np.all(np.isclose(kept, finger_tip, atol=1e-3), axis=1))


def _example_observation():
    rgb = np.asarray(Image.open(EXAMPLE / "rgb.png"))
    depth = np.asarray(Image.open(EXAMPLE / "depth.png")).astype(np.float32) / 1000
    K = np.asarray(json.loads((EXAMPLE / "intrinsics.json").read_text())["K"], np.float32)
    mask = np.asarray(Image.open(EXAMPLE / "mask.png")) > 0
    q = np.asarray(json.loads((EXAMPLE / "joints.json").read_text())["q"])
    return selgrasp.Observation(rgb, depth, K, mask), q


def test_known_obstacles_and_the_approach_corridor_reject_grasps():
    from selgrasp.config import CollisionConfig, PipelineConfig
    from selgrasp.pipeline import RobotState, run

    observation, q = _example_observation()
    state = RobotState(joints=q)
    paper = run(observation, PipelineConfig(collision=CollisionConfig(approach_checks=0)), state)
    corridor = run(observation, PipelineConfig(), state)
    free_paper, free_corridor = paper.stage_masks["collision_free"], corridor.stage_masks["collision_free"]
    assert not np.any(free_corridor & ~free_paper) and free_corridor.sum() > 0  # the corridor only removes
    # a block of points where the chosen grasp's hand will be (base frame) rules that grasp out
    chosen = corridor.chosen
    T_base_grasp = corridor.T_base_camera @ corridor.grasps.poses[chosen]
    local = np.stack(np.meshgrid(*[np.linspace(-0.02, 0.02, 5)] * 2, [0.05], indexing="ij"), -1).reshape(-1, 3)
    block = local @ T_base_grasp[:3, :3].T + T_base_grasp[:3, 3]  # in the palm, 5 cm out from the base
    blocked = run(observation, PipelineConfig(), state, known_obstacles=block)
    assert not blocked.stage_masks["collision_free"][chosen] and blocked.chosen != chosen
    with pytest.raises(ValueError, match="known_obstacles"):
        run(observation, PipelineConfig(), state, known_obstacles=block[:, :2])
    with pytest.raises(ValueError, match="robot pose"):
        run(observation, PipelineConfig(), None, known_obstacles=block)


def test_stage_11_keeps_the_orientation_survivors_whose_approach_is_free():
    from selgrasp.config import PipelineConfig
    from selgrasp.pipeline import RobotState, run

    observation, q = _example_observation()
    # the scene cloud alone decides; the sampler's grasps, not refined against the scene: some collide
    no_plane = PipelineConfig(grasp_generator="antipodal", support=SupportConfig(estimate=False))
    result = run(observation, no_plane, RobotState(joints=q))
    c, g, gripper = result.config.collision, result.grasps, selgrasp.load_gripper()
    hit = np.zeros(len(g.poses), bool)  # every generated candidate, backed off along its approach (+z)
    for back in np.linspace(0.0, result.config.robot.pregrasp_distance, c.approach_checks + 1):
        poses = np.where(g.valid[:, None, None], g.poses, np.eye(4))  # an invalid slot's pose may be NaN
        poses[:, :3, 3] -= back * g.poses[:, :3, 2]
        hit |= selgrasp.check_collisions(poses, result.scene_points, gripper, g.widths, c.margin, c.backend)
    kept = result.stage_masks["orientation"]
    assert 0 < np.sum(kept & ~hit) < kept.sum()
    np.testing.assert_array_equal(result.stage_masks["collision_free"], kept & ~hit)


def test_the_survivors_are_ranked_by_the_generators_priority():
    from selgrasp.config import PipelineConfig
    from selgrasp.models import make_generator
    from selgrasp.pipeline import run

    observation, _ = _example_observation()
    config = PipelineConfig(grasp_generator="antipodal", support=SupportConfig(estimate=False))  # no plane: the
    sampler = make_generator(config, selgrasp.load_gripper())  # fully closed hand's clearance does not come first

    def reversed_priority(*args):  # the sampler's grasps, the lowest score first
        grasps = sampler(*args)
        return grasps._replace(priority=1.0 - grasps.scores)

    result = run(observation, config, generator=reversed_priority)
    key = result.grasps.ranking_key()[result.ranking]
    assert len(key) > 1 and np.all(np.diff(key) <= 0) and result.chosen == result.ranking[0]
    np.testing.assert_allclose(key, 1.0 - result.grasps.scores[result.ranking])


def test_two_generators_combined_try_the_first_ones_grasps_first():
    from selgrasp.config import PipelineConfig
    from selgrasp.models import make_generator
    from selgrasp.models.combined import CombinedGenerator
    from selgrasp.pipeline.runner import FIRST_ALONE, run

    observation, _ = _example_observation()
    base = PipelineConfig()  # the table estimated: the learned generator has its up-normal
    alone = run(observation, dataclasses.replace(base, grasp_generator="antipodal"))
    lazy = run(observation, dataclasses.replace(base, grasp_generator="antipodal+graspnet"))
    assert lazy.chosen == alone.chosen and lazy.grasps.poses.shape == alone.grasps.poses.shape  # the first alone
    assert lazy.config.grasp_generator == "antipodal+graspnet"
    pair = make_generator(dataclasses.replace(base, grasp_generator="antipodal+graspnet"), selgrasp.load_gripper())
    assert run(observation, base, generator=pair).chosen == alone.chosen
    assert pair.second._generator is None  # never needed: the learned generator's weights were not even loaded
    both = run(observation, base, generator=pair.both())
    first = alone.grasps.poses.shape[0]
    assert both.grasps.poses.shape[0] == first + 1000
    np.testing.assert_array_equal(both.grasps.poses[:first], alone.grasps.poses)  # its grasps, as alone
    assert both.chosen == alone.chosen  # the sampler's pick stands where it has one
    survivors = both.stage_masks["collision_free"]
    assert survivors[first:].any() and np.all(np.diff(both.grasps.tiers()[both.ranking]) >= 0)
    np.testing.assert_array_equal(both.grasps.ranking_key()[:first], alone.grasps.ranking_key())
    sampler = make_generator(dataclasses.replace(base, grasp_generator="antipodal"), selgrasp.load_gripper())

    def none_valid(*args):  # the first proposes nothing: the second's grasps are chosen
        grasps = sampler(*args)
        return grasps._replace(valid=np.zeros_like(grasps.valid), rejected=None, priority=None)

    learned = make_generator(dataclasses.replace(base, grasp_generator="graspnet"), selgrasp.load_gripper())
    fallback = run(observation, base, generator=CombinedGenerator(none_valid, learned))  # lazy: two plans
    assert fallback.chosen is not None and fallback.chosen >= first
    assert fallback.rejections["9 grasp generation"] == {"not generated": first}
    assert fallback.timings_ms[FIRST_ALONE] > 0


def test_the_timings_account_for_the_whole_run():
    import time

    from selgrasp.config import PipelineConfig
    from selgrasp.pipeline.runner import BETWEEN_STAGES, RobotState, run

    observation, q = _example_observation()
    start = time.perf_counter()
    result = run(observation, PipelineConfig(), RobotState(joints=q))
    wall_ms = 1e3 * (time.perf_counter() - start)
    stages = {k: v for k, v in result.timings_ms.items() if k != BETWEEN_STAGES}
    assert len(stages) >= 10 and all(v > 0 for v in stages.values()) and result.timings_ms[BETWEEN_STAGES] >= 0
    assert wall_ms - 10 < sum(result.timings_ms.values()) <= wall_ms  # run() only adds its call and return


def test_an_arm_that_must_stay_high_is_checked_at_stage_12_s_poses_and_all_along_the_path():
    import dataclasses

    from selgrasp.config import PipelineConfig
    from selgrasp.pipeline.motion import MOTION_ATTEMPTS, MotionInputs, plan_motion
    from selgrasp.pipeline.runner import RobotState, run

    observation, q = _example_observation()
    config = PipelineConfig()
    result = run(observation, config, RobotState(joints=q))
    reachable = result.stage_masks["reachable"]
    assert result.chosen is not None and reachable.sum() > 10
    on_branch = ur5.branch(result.joints_grasp[reachable]) == ur5.branch(q)  # (R, 3): where the lines end
    assert on_branch.all(), on_branch.mean(axis=0)

    def lowest_joint(joints):  # (G, 3, 6) -> (G,): the lowest joint from the shoulder on, at any of the 3 poses
        return np.asarray(ur5.joint_origins(joints), np.float64)[..., 2:, 2].min(axis=(-1, -2))

    height = float(np.median(lowest_joint(result.joints_grasp[reachable])))
    raised = dataclasses.replace(config, robot=dataclasses.replace(config.robot, min_link_height=height))
    higher = run(observation, raised, RobotState(joints=q)).stage_masks["reachable"]
    assert 0 < higher.sum() < reachable.sum() and not (higher & ~reachable).any()
    np.testing.assert_array_equal(higher, reachable & (lowest_joint(result.joints_grasp) >= height))

    too_high = dataclasses.replace(config, robot=dataclasses.replace(config.robot, min_link_height=5.0))
    blocked = run(observation, too_high, RobotState(joints=q))
    assert blocked.counts["grasps_reachable"] == 0 and blocked.chosen is None and blocked.trajectory is None
    motion = MotionInputs(too_high, selgrasp.load_gripper(), HandEyeMount(), result.scene_points, result.grasps.poses,
                          result.joints_grasp, result.T_base_camera, q)
    chosen, trajectory, _, _, rejections = plan_motion(result.ranking, motion)  # stage 13 checks every waypoint
    assert chosen is None and trajectory is None
    assert rejections == {"arm below robot.min_link_height": min(len(result.ranking), MOTION_ATTEMPTS)}


def test_the_arm_keeps_clear_of_known_obstacles_on_its_way():
    from selgrasp.config import PipelineConfig
    from selgrasp.pipeline import RobotState, run
    from selgrasp.robot import ur5
    from selgrasp.robot.arm_clearance import ArmClearance

    observation, q = _example_observation()
    state = RobotState(joints=q)
    config = PipelineConfig(grasp_generator="antipodal", support=SupportConfig(estimate=False))  # weight-free
    free = run(observation, config, state)
    # points around the forearm's middle at the planned grasp (or lift, or pre-grasp: the first clear of the arm
    # where it stands now): that path is no longer allowed
    for pose in free.joints_grasp[free.chosen][[1, 2, 0]]:
        elbow, wrist = np.asarray(ur5.joint_origins(pose), np.float64)[[2, 3]]
        block = (elbow + wrist) / 2 + np.random.default_rng(0).normal(0.0, 0.003, (50, 3))
        if ArmClearance(block, 0.02).clear(q[None]).all():
            break
    assert ArmClearance(block, 0.02).clear(q[None]).all()
    assert not ArmClearance(block, 0.0).clear(free.trajectory.q).all()
    blocked = run(observation, config, state, known_obstacles=block)
    assert blocked.trajectory is not None  # another IK branch (elbow elsewhere) or grasp, whose arm passes it
    margin = PipelineConfig().collision.arm_margin
    assert ArmClearance(block, margin).clear(blocked.trajectory.q[1:]).all()


def test_the_jax_backend_runs_with_a_support_plane_and_agrees_with_the_default():
    # the JAX backend returns read-only host arrays; the plane's verdicts are or-ed into stage 11's
    from selgrasp.config import CollisionConfig, PipelineConfig
    from selgrasp.pipeline import RobotState, run

    observation, q = _example_observation()
    counts = {}
    for backend in ("jax", "auto"):
        config = PipelineConfig(collision=CollisionConfig(backend=backend, plane=(0.0, 0.0, 1.0, 0.0),
                                                          plane_frame="base"))
        counts[backend] = run(observation, config, RobotState(joints=q)).counts["grasps_collision_free"]
    assert counts["jax"] == counts["auto"] > 0


def test_the_hand_closes_on_the_target_above_the_plane_and_closed_fully_it_ranks_later():
    # the 2F-140's pads go deeper as they close: level planes between the open, the closed-on-the-target and
    # the fully closed fingertips
    from selgrasp.config import CollisionConfig, PipelineConfig
    from selgrasp.kernels.plane import plane_clearance
    from selgrasp.pipeline import RobotState, run

    observation, q = _example_observation()
    config = PipelineConfig(grasp_generator="antipodal")  # told the base's +z either way: the same candidates
    first = run(observation, config, RobotState(joints=q))
    gripper = selgrasp.load_gripper()
    up = first.T_base_camera[2, :3].astype(np.float64)  # the base's +z in the camera frame

    def lowest(poses, widths):  # the hand's lowest point over the plane through the camera, m
        return np.asarray(plane_clearance(poses, widths, *gripper.hull_vertices(), gripper.sdf(), np.append(up, 0.0)))

    g, ranked = first.grasps, first.ranking
    closed = gripper.closed_widths(g.poses[ranked], g.widths[ranked], first.object_points)
    heights = np.stack([lowest(g.poses[ranked], w) for w in (g.widths[ranked], closed, np.zeros(len(ranked)))])
    apart = np.flatnonzero((heights[0] - heights[1] > 0.003) & (heights[1] - heights[2] > 0.003))
    assert len(apart) and np.all(g.poses[ranked[apart], :3, 2] @ up < -0.3)  # downwards: closing goes lower
    chosen, (at_width, on_target, fully) = ranked[apart[0]], heights[:, apart[0]]
    for height, free in (((at_width + on_target) / 2, False), ((on_target + fully) / 2, True)):
        plane = (*up, -height)
        second = run(observation, dataclasses.replace(config, collision=CollisionConfig(plane=plane)),
                     RobotState(joints=q))
        assert second.stage_masks["orientation"][chosen]  # same candidates: only the plane check differs
        assert second.stage_masks["collision_free"][chosen] == free
    ranked = second.ranking  # the fully closed hand clear of the plane first, this grasp among the others
    clear = lowest(second.grasps.poses[ranked], np.zeros(len(ranked))) - height >= 0
    assert not clear[list(ranked).index(chosen)] and np.all(np.diff(clear.astype(int)) <= 0)


def test_every_rejection_has_a_reason_and_the_cli_prints_them(tmp_path, capsys):
    from selgrasp.pipeline import run

    obs = selgrasp.load_observation(EXAMPLE / "rgb.png", EXAMPLE / "depth.png", EXAMPLE / "intrinsics.json",
                                    1000.0, EXAMPLE / "mask.png")
    result = run(obs, selgrasp.PipelineConfig(grasp_generator="antipodal"),
                 selgrasp.RobotState(joints=np.asarray(json.loads((EXAMPLE / "joints.json").read_text())["q"])))
    c, r = result.counts, result.rejections
    assert sum(r["9 grasp generation"].values()) == c["candidates"] - c["grasps_generated"]
    assert sum(r["10 score and orientation filter"].values()) == c["grasps_generated"] - c["grasps_orientation"]
    assert sum(r["11 collision check"].values()) == c["grasps_orientation"] - c["grasps_collision_free"]
    assert sum(r["12-13 IK and arm clearance"].values()) == c["grasps_collision_free"] - c["grasps_reachable"]
    assert r["13 path"] == result.path_rejections
    assert set(r["9 grasp generation"]) <= set(selgrasp.types.GENERATOR_REJECTIONS[1:])
    config = tmp_path / "strict.yaml"
    config.write_text("filters:\n  min_score: 1.0\n")  # scores are at most 1
    assert main(plan_args(tmp_path / "out", "--config", str(config))) == 0
    printed = capsys.readouterr().out
    assert "no grasp survived" in printed and "10 score and orientation filter:" in printed and "score <= 1" in printed
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["rejections"]["10 score and orientation filter"]["score <= 1"] > 0
