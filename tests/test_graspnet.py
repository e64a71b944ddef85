"""The learned generator: canonical frame, PointNet++ pieces, symmetric loss, sampling, refinement, training
and weights on disk (tiny networks on CPU)."""

import dataclasses
import os

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import selgrasp
from selgrasp.config import GraspNetConfig, PipelineConfig
from selgrasp.kernels.collision import penetration_cost
from selgrasp.kernels.plane import plane_clearance
from selgrasp.models.graspnet import GraspNet, GraspNetGenerator, ModelConfig, load_weights, save_weights
from selgrasp.models.graspnet.frames import SWAPPED, canonical_frame, control_point_distance, control_points
from selgrasp.models.graspnet.pointnet2 import ball_query, farthest_point_sample
from selgrasp.models.graspnet.train import TrainConfig, train

TINY = ModelConfig(points=128, centres=(32, 8), neighbours=(8, 8), features=(16, 32, 64), latent=2, hidden=64,
                   evaluator=16)


@pytest.fixture(scope="module")
def gripper():
    return selgrasp.load_gripper()


def _cloud(rng, n=400):
    return rng.normal(0, 0.02, (n, 3)) * [1.0, 0.6, 1.2]


def test_the_canonical_cloud_does_not_depend_on_the_camera_roll():
    rng = np.random.default_rng(0)
    world = _cloud(rng) + [0.0, 0.0, 0.05]
    eye = np.array([-0.3, 0.1, 0.3])
    clouds = []
    for roll in (0.0, 1.0, 2.5):
        z = -eye / np.linalg.norm(eye)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        R_wc = np.column_stack([x, np.cross(z, x), z]) @ Rotation.from_euler("z", roll).as_matrix()
        camera = (world - eye) @ R_wc
        T = canonical_frame(camera, np.ones(len(camera), bool), R_wc.T @ [0, 0, 1.0])
        clouds.append(camera @ T[:3, :3].T + T[:3, 3])
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(clouds[0], clouds[1], atol=1e-9)
    np.testing.assert_allclose(clouds[0], clouds[2], atol=1e-9)
    np.testing.assert_allclose(clouds[0].mean(axis=0), 0.0, atol=1e-9)


def test_farthest_point_sampling_and_ball_query():
    points = jnp.asarray(np.random.default_rng(1).uniform(-1, 1, (500, 3)), jnp.float32)
    chosen = np.asarray(farthest_point_sample(points, 20))
    assert len(set(chosen.tolist())) == 20
    spread = np.linalg.norm(np.asarray(points)[chosen][:, None] - np.asarray(points)[chosen][None], axis=-1)
    assert spread[~np.eye(20, dtype=bool)].min() > 0.3  # well spread, not clustered
    group = np.asarray(ball_query(points, points[chosen], 0.3, 16))
    d = np.linalg.norm(np.asarray(points)[group] - np.asarray(points)[chosen][:, None], axis=-1)
    assert np.all(d <= 0.3 + 1e-6)


def test_the_control_point_distance_does_not_tell_the_fingers_apart(gripper):
    cp = jnp.asarray(control_points(gripper))
    turned = cp @ jnp.diag(jnp.array([-1.0, -1.0, 1.0]))  # the same grasp turned by pi about its approach
    assert float(control_point_distance(turned, cp)) < 1e-7
    assert np.array_equal(np.asarray(turned), np.asarray(cp)[SWAPPED])
    assert float(control_point_distance(cp + jnp.array([0.01, 0, 0]), cp)) == pytest.approx(0.01, rel=1e-5)


def test_sampling_is_deterministic_valid_and_in_the_camera_frame(gripper):
    model = GraspNet(TINY, jax.random.key(0))
    generator = GraspNetGenerator(gripper, GraspNetConfig(num_candidates=64), model)
    rng = np.random.default_rng(2)
    points = _cloud(rng) + [0.0, 0.0, 0.4]
    up = np.array([0.0, -1.0, 0.0])
    a = generator(jax.random.key(3), points, np.ones(len(points), bool), support_normal=up)
    b = generator(jax.random.key(3), points, np.ones(len(points), bool), support_normal=up)
    np.testing.assert_array_equal(np.asarray(a.poses), np.asarray(b.poses))
    R = np.asarray(a.poses)[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-5)
    assert np.all(np.asarray(a.valid)) and a.poses.shape == (64, 4, 4)
    assert np.all((np.asarray(a.scores) > 0) & (np.asarray(a.scores) < 1))
    assert np.all((np.asarray(a.widths) > 0) & (np.asarray(a.widths) < gripper.max_width))
    # grasps come out near the cloud (an untrained decoder is near the canonical origin = the centroid)
    assert np.median(np.linalg.norm(np.asarray(a.poses)[:, :3, 3] - points.mean(0), axis=1)) < 0.3


def test_bad_inputs_are_named(gripper):
    generator = GraspNetGenerator(gripper, GraspNetConfig(num_candidates=8), GraspNet(TINY, jax.random.key(0)))
    points = np.zeros((10, 3))
    with pytest.raises(ValueError, match="support_normal"):
        generator(jax.random.key(0), points, np.ones(10, bool))
    with pytest.raises(ValueError, match="support_normal"):
        generator(jax.random.key(0), points, np.ones(10, bool), support_normal=np.array([0, 2.0, 0]))
    with pytest.raises(ValueError, match="points, valid"):
        generator(jax.random.key(0), points, np.ones(9, bool), support_normal=np.array([0, 1.0, 0]))
    with pytest.raises(ValueError, match="scene_points"):
        generator(jax.random.key(0), points, np.ones(10, bool), support_normal=np.array([0, 1.0, 0]),
                  scene_points=np.zeros((5, 2)))
    with pytest.raises(ValueError, match="support_plane"):
        generator(jax.random.key(0), points, np.ones(10, bool), support_normal=np.array([0, 1.0, 0]),
                  scene_points=np.zeros((5, 3)), support_plane=np.array([0, 2.0, 0, 0]))
    with pytest.raises(FileNotFoundError, match="train-generator"):
        load_weights("/nonexistent/graspnet.eqx")


def test_weights_load_once_per_file_version(tmp_path):
    path = save_weights(GraspNet(TINY, jax.random.key(0)), tmp_path / "graspnet.eqx", dict(note="a"))
    first = load_weights(path)
    assert load_weights(str(path)) is first  # the same file, unchanged: the model already loaded
    stat = path.stat()
    save_weights(GraspNet(TINY, jax.random.key(1)), path, dict(note="b"))
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))  # rewritten: a new version, loaded anew
    second = load_weights(path)
    first_leaf, second_leaf = (jax.tree_util.tree_leaves(eqx.filter(m, eqx.is_inexact_array))[0]
                               for m in (first, second))
    assert second is not first and not np.array_equal(first_leaf, second_leaf)


def test_refinement_lowers_the_penetration_of_grasps_into_the_scene(gripper):
    model = GraspNet(TINY, jax.random.key(0))
    rng = np.random.default_rng(4)
    points = _cloud(rng) + [0.0, 0.0, 0.4]
    scene = np.concatenate([points, rng.uniform(-0.15, 0.15, (1500, 3)) * [1, 1, 0.05] + [0, 0.05, 0.4]])
    up = np.array([0.0, -1.0, 0.0])
    costs = []
    for steps in (0, 8):
        config = GraspNetConfig(num_candidates=64, refine_steps=steps, refine_points=512)
        g = GraspNetGenerator(gripper, config, model)(jax.random.key(5), points, np.ones(len(points), bool),
                                                      support_normal=up, scene_points=scene)
        costs.append(np.asarray(penetration_cost(g.poses, jnp.asarray(scene, jnp.float32), gripper, g.widths,
                                                 margin=0.003)))
    hit = costs[0] > 0
    assert hit.sum() > 10
    assert np.mean(costs[1][hit] < costs[0][hit]) > 0.8
    assert costs[1].sum() < 0.5 * costs[0].sum()


def test_refinement_lifts_grasps_above_the_support_plane_and_opens_within_its_cap(gripper):
    model = GraspNet(TINY, jax.random.key(0))
    rng = np.random.default_rng(7)
    up = np.array([0.0, -1.0, 0.0])
    points = _cloud(rng) + [0.0, 0.0, 0.4]
    plane = np.array([*up, points[:, 1].max() + 0.002])  # n . p + d > 0 above: just under the cloud's bottom
    hull = gripper.hull_vertices()
    out = {}
    for name, steps, support_plane in (("none", 0, None), ("scene", 8, None), ("plane", 8, plane)):
        config = GraspNetConfig(num_candidates=64, refine_steps=steps, refine_points=256)
        g = GraspNetGenerator(gripper, config, model)(jax.random.key(8), points, np.ones(len(points), bool),
                                                      support_normal=up, scene_points=points,
                                                      support_plane=support_plane)
        out[name] = g, np.asarray(plane_clearance(g.poses, g.widths, *hull, gripper.sdf(), plane))
    below = out["none"][1] < 0
    assert below.sum() > 10
    depth = {name: np.sum(np.maximum(-clear, 0.0)) for name, (_, clear) in out.items()}
    assert depth["plane"] < 0.5 * depth["scene"]
    opened = np.asarray(out["plane"][0].widths) - np.asarray(out["none"][0].widths)
    assert np.all(np.abs(opened) <= 8 * GraspNetConfig().max_opening + 1e-6) and np.any(np.abs(opened) > 1e-4)
    assert np.all((np.asarray(out["plane"][0].widths) >= 0) & (np.asarray(out["plane"][0].widths) <= gripper.max_width))
    for g, _ in out.values():  # rigid to well within the engine's check (float32 products drifted to 1.4e-4)
        R = np.asarray(g.poses)[:, :3, :3]
        assert np.abs(np.einsum("gji,gjk->gik", R, R) - np.eye(3)).max() < 1e-5
        assert np.allclose(np.linalg.det(R), 1.0, atol=1e-5)


def _toy_shards(folder, objects=6, first=0):
    """Shards shaped as make-grasp-data's: a box-like cloud per object and grasps around it whose success is
    'approach from above' (learnable); seeds ``first``.."""
    rng = np.random.default_rng(6 + first)
    for o in range(first, first + objects):
        world = rng.normal(0, 0.02, (256, 3)) + [0, 0, 0.1]
        T_wc = np.eye(4)
        T_wc[:3, :3] = Rotation.from_euler("x", np.pi - 0.7).as_matrix()
        T_wc[:3, 3] = [0.0, 0.3, 0.4]
        camera = (world - T_wc[:3, 3]) @ T_wc[:3, :3]
        R = Rotation.random(60, random_state=rng).as_matrix()
        T = np.tile(np.eye(4), (60, 1, 1))
        T[:, :3, :3] = R
        T[:, :3, 3] = world.mean(0) - 0.15 * R[:, :, 2]
        success = R[:, 2, 2] < -0.5  # approach pointing down
        np.savez(folder / f"object_{o:06d}.npz", points=camera[None].astype(np.float16),
                 T_world_camera=T_wc[None].astype(np.float32), T_world_grasp=T.astype(np.float32),
                 widths=np.full(60, 0.06, np.float32), source=np.zeros(60, np.int8), success=success,
                 reason=np.where(success, 0, 3).astype(np.int8), kind=np.array("box"), size=np.float32(0.08),
                 seed=np.int64(o))


def test_training_lowers_the_losses_resumes_and_the_weights_round_trip(tmp_path, gripper):
    _toy_shards(tmp_path)
    cfg = TrainConfig(steps=60, clouds=4, positives=4, evaluated=8, learning_rate=3e-3, checkpoint_every=30)
    model, log = train(tmp_path, gripper, tmp_path / "ckpt", cfg, TINY)
    first, last = log["train"][0], log["train"][-1]
    assert last["step"] == 60
    cfg2 = TrainConfig(steps=200, clouds=4, positives=4, evaluated=8, learning_rate=3e-3, checkpoint_every=30)
    model, log = train(tmp_path, gripper, tmp_path / "ckpt", cfg2, TINY)  # resumes at step 60
    assert [r["step"] for r in log["train"]] == [60, 100, 200]
    last = log["train"][-1]
    assert last["control_points"] < first["control_points"]
    assert last["evaluator"] < first["evaluator"] and last["accuracy"] > 0.75
    path = save_weights(model, tmp_path / "w" / "graspnet.eqx", dict(note="test"))
    loaded = load_weights(path)
    for a, b in zip(jax.tree_util.tree_leaves(eqx.filter(model, eqx.is_array)),
                    jax.tree_util.tree_leaves(eqx.filter(loaded, eqx.is_array)), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-3, atol=2e-4)
    assert loaded.config == TINY
    # fine-tuning starts from the given weights (fresh checkpoints), not from scratch
    tuned, log = train(tmp_path, gripper, tmp_path / "ckpt2", cfg, init=loaded)
    assert log["train"][0]["control_points"] < first["control_points"] and tuned.config == TINY


def test_the_pipeline_runs_the_learned_generator_and_hands_it_the_scene(gripper):
    import dataclasses
    from importlib import resources
    from pathlib import Path

    from selgrasp.config import PipelineConfig
    from selgrasp.pipeline import RobotState, load_observation, run

    example = Path(str(resources.files("selgrasp") / "assets" / "example"))
    obs = load_observation(example / "rgb.png", example / "depth.png", example / "intrinsics.json", 1000.0,
                           example / "mask.png")
    config = dataclasses.replace(PipelineConfig.from_yaml(example / "config.yaml"), grasp_generator="graspnet")
    seen = {}

    class Recording(GraspNetGenerator):
        def __call__(self, *args, **kwargs):
            seen.update(kwargs, support_normal=args[4])
            return super().__call__(*args, **kwargs)

    generator = Recording(gripper, GraspNetConfig(num_candidates=32, refine_steps=1, refine_points=128),
                          GraspNet(TINY, jax.random.key(0)))
    result = run(obs, config, RobotState(joints=np.asarray([0.0, -1.5, 1.1, -0.7, -np.pi / 2, 0.0])),
                 generator=generator)
    assert result.counts["candidates"] == 32 and result.grasps.poses.shape == (32, 4, 4)
    assert seen["scene_points"].shape[1] == 3 and len(seen["scene_points"]) > 100
    np.testing.assert_allclose(seen["support_plane"][:3], seen["support_normal"], atol=1e-6)  # the bed plane too
    with pytest.raises(FileNotFoundError, match="train-generator"):
        run(obs, dataclasses.replace(config, graspnet=GraspNetConfig(weights="/nonexistent.eqx")),
            RobotState(joints=np.asarray([0.0, -1.5, 1.1, -0.7, -np.pi / 2, 0.0])))
    # without a plane (none given, none estimated) the support is the base's +z (the robot pose is known),
    # without both an error says so
    planeless = dataclasses.replace(config, collision=dataclasses.replace(config.collision, plane=None),
                                    support=dataclasses.replace(config.support, estimate=False))
    seen.clear()
    result = run(obs, planeless, RobotState(joints=np.asarray([0.0, -1.5, 1.1, -0.7, -np.pi / 2, 0.0])),
                 generator=generator)
    np.testing.assert_allclose(seen["support_normal"], result.T_base_camera[2, :3], atol=1e-6)
    assert "support_plane" not in seen
    with pytest.raises(ValueError, match="robot pose"):
        run(obs, planeless, generator=generator)
    # with the estimate on (the default), the table under the object is the support
    seen.clear()
    estimated = run(obs, dataclasses.replace(planeless, support=config.support), generator=generator)
    assert estimated.support.source == "estimated"
    np.testing.assert_allclose(seen["support_plane"], estimated.support.plane, atol=1e-6)


def test_the_dataset_joins_folders_and_refuses_a_shard_in_two(tmp_path):
    from selgrasp.models.graspnet.train import load_dataset

    table, printer = tmp_path / "table", tmp_path / "printer"
    table.mkdir(), printer.mkdir()
    _toy_shards(table, objects=3)
    _toy_shards(printer, objects=2, first=3)
    data = load_dataset([table, printer])
    assert data.objects == [f"object_{k:06d}" for k in range(5)] and data.grasps.shape[0] == 5
    np.testing.assert_array_equal(np.unique(data.cloud_object), np.arange(5))
    _toy_shards(printer, objects=1, first=2)
    with pytest.raises(ValueError, match=r"object_000002\.npz is in both .*table and .*printer"):
        load_dataset([table, printer])
    with pytest.raises(FileNotFoundError, match="no object_"):
        load_dataset([table, tmp_path / "empty"])


def test_folder_weights_set_each_folders_share_of_the_drawn_clouds(tmp_path):
    from selgrasp.models.graspnet.train import _draw, load_dataset

    table, printer = tmp_path / "table", tmp_path / "printer"
    table.mkdir(), printer.mkdir()
    _toy_shards(table, objects=4)
    _toy_shards(printer, objects=1, first=4)  # one cloud of five: drawn 20 % of the time unweighted
    data = load_dataset([table, printer], folder_weights=[1.0, 3.0])
    cfg = TrainConfig(clouds=4000)
    share = np.mean(data.cloud_object[_draw(np.random.default_rng(0), data, cfg)["cloud"]] == 4)
    assert abs(share - 0.75) < 0.03
    assert data.subset(np.array([3, 4])).cloud_weight.tolist() == [0.25, 3.0]
    assert load_dataset([table, printer]).cloud_weight is None
    for bad in ([1.0], [1.0, -1.0], [0.0, 0.0]):
        with pytest.raises(ValueError, match="data weights: expected one weight >= 0 per folder"):
            load_dataset([table, printer], folder_weights=bad)


def test_the_vae_can_learn_only_the_grasps_that_face_the_camera(tmp_path):
    from selgrasp.models.graspnet.train import _draw, load_dataset

    _toy_shards(tmp_path)
    data = load_dataset(tmp_path)
    T_wc = np.load(tmp_path / "object_000000.npz")["T_world_camera"][0].astype(np.float64)
    T_canon_camera = data.T_canon_world[0].astype(np.float64) @ T_wc
    np.testing.assert_allclose(data.view_axis[0], T_canon_camera[:3, 2], atol=1e-5)

    def angles(limit_deg):
        cfg = TrainConfig(clouds=64, positives=8, vae_max_approach=np.radians(limit_deg))
        draw = _draw(np.random.default_rng(0), data, cfg)
        c, o = draw["cloud"], data.cloud_object[draw["cloud"]]
        approach = data.grasps[o[:, None], draw["vae"], :3, 2]  # world
        axis = np.einsum("bji,bj->bi", data.T_canon_world[c, :3, :3], data.view_axis[c])  # back to world
        cos = np.einsum("bgi,bi->bg", approach, axis)[draw["vae_mask"]]
        assert data.success[o[:, None], draw["vae"]][draw["vae_mask"]].all()  # held grasps only
        return np.degrees(np.arccos(np.clip(cos, -1, 1)))

    assert angles(180).max() > 70  # all held grasps: some far from the view's axis
    facing = angles(60)
    assert facing.size and facing.max() <= 60 + 1e-3


def test_auto_prefers_the_learned_generator_where_the_support_is_given_and_the_sampler_where_estimated(gripper):
    import dataclasses

    from selgrasp.config import PipelineConfig
    from selgrasp.models import generator_name, make_generator

    config = PipelineConfig()
    assert config.grasp_generator == "auto"
    assert generator_name(config, "given") == "graspnet+antipodal"
    assert generator_name(config, "estimated") == "antipodal+graspnet"
    assert generator_name(config, None) == "antipodal"
    assert generator_name(dataclasses.replace(config, grasp_generator="antipodal"), "given") == "antipodal"
    with pytest.raises(ValueError, match="support"):
        generator_name(config, True)
    with pytest.raises(ValueError, match="auto"):
        make_generator(config, gripper)


def _walled_shards(folder, objects=8):
    """Toy shards where only the scene tells success: the same blob, a wall beside it on a side drawn per
    object; grasps whose hand comes from the wall's side fail."""
    rng = np.random.default_rng(9)
    T_wc = np.eye(4)
    T_wc[:3, :3] = Rotation.from_euler("x", np.pi - 0.7).as_matrix()
    T_wc[:3, 3] = [0.0, 0.3, 0.4]
    for o in range(objects):
        world = rng.normal(0, 0.02, (256, 3)) + [0, 0, 0.1]
        side = rng.choice([-1.0, 1.0])
        wall = np.column_stack([np.full(256, 0.07 * side), rng.uniform(-0.08, 0.08, 256), rng.uniform(0.05, 0.2, 256)])
        R = Rotation.random(80, random_state=rng).as_matrix()
        T = np.tile(np.eye(4), (80, 1, 1))
        T[:, :3, :3] = R
        T[:, :3, 3] = world.mean(0) - 0.15 * R[:, :, 2]
        success = R[:, 0, 2] * side > 0.2  # the approach points at the wall: the hand comes from the other side
        to_camera = [(p - T_wc[:3, 3]) @ T_wc[:3, :3] for p in (world, np.concatenate([world[:64], wall]))]
        np.savez(folder / f"object_{o:06d}.npz", points=to_camera[0][None].astype(np.float16),
                 scene_points=to_camera[1][None].astype(np.float16), T_world_camera=T_wc[None].astype(np.float32),
                 T_world_grasp=T.astype(np.float32), widths=np.full(80, 0.06, np.float32),
                 source=np.zeros(80, np.int8), success=success, reason=np.where(success, 0, 3).astype(np.int8),
                 kind=np.array("box"), size=np.float32(0.08), seed=np.int64(o))


def test_a_model_that_sees_the_scene_learns_what_the_scene_decides(tmp_path, gripper):
    import dataclasses

    _walled_shards(tmp_path)
    cfg = TrainConfig(steps=150, clouds=8, positives=2, evaluated=16, learning_rate=3e-3, validation=0.0,
                      checkpoint_every=1000)
    seeing = dataclasses.replace(TINY, scene_points=64)
    blind, blind_log = train(tmp_path, gripper, tmp_path / "blind", cfg, TINY)
    model, log = train(tmp_path, gripper, tmp_path / "seeing", cfg, seeing)
    print("evaluator accuracy, blind / seeing:", blind_log["train"][-1]["accuracy"], log["train"][-1]["accuracy"])
    assert log["train"][-1]["accuracy"] > blind_log["train"][-1]["accuracy"] + 0.1
    with pytest.raises(ValueError, match="scene"):
        model.encode(jnp.zeros((128, 3)))
    generator = GraspNetGenerator(gripper, GraspNetConfig(num_candidates=32, refine_steps=0), model)
    assert generator.wants_scene and not GraspNetGenerator(gripper, GraspNetConfig(refine_steps=0), blind).wants_scene
    data = np.load(tmp_path / "object_000000.npz")
    points, scene = (data[k][0].astype(np.float32) for k in ("points", "scene_points"))
    up = Rotation.from_euler("x", np.pi - 0.7).as_matrix().T @ [0.0, 0.0, 1.0]  # world +z, camera frame
    grasps = generator(jax.random.key(1), points, np.ones(len(points), bool), support_normal=up,
                       scene_points=scene)
    assert np.all(np.asarray(grasps.valid)) and np.all(np.isfinite(np.asarray(grasps.scores)))
    with pytest.raises(ValueError, match="scene_points"):
        generator(jax.random.key(1), points, np.ones(len(points), bool), support_normal=up)
    (tmp_path / "old").mkdir()
    _toy_shards(tmp_path / "old")  # shards without scene points
    with pytest.raises(ValueError, match="scene_points"):
        train(tmp_path / "old", gripper, tmp_path / "x", cfg, seeing)


def test_seating_puts_the_object_deep_between_the_pads_and_fits_the_opening(gripper):
    from selgrasp.models.graspnet.frames import pad_geometry
    from selgrasp.models.graspnet.generator import _seat
    from selgrasp.models.graspnet.model import SCALE

    rng = np.random.default_rng(2)
    cloud = rng.uniform([-0.02, -0.01, 0.0], [0.02, 0.01, 0.06], (500, 3)) / SCALE  # 4 x 2 x 6 cm, top at 6 cm
    R = np.stack([np.diag([1.0, -1.0, -1.0])] * 2)  # approach -z (down onto the top), closing along x
    t = np.array([[0.0, 0.0, 0.30], [0.5, 0.0, 0.30]]) / SCALE  # above it; the second 50 cm to the side
    w = np.full(2, 0.9)
    t1, w1 = (np.asarray(a) for a in _seat(jnp.asarray(R), jnp.asarray(t), jnp.asarray(w), jnp.asarray(cloud),
                                           pad_geometry(gripper), 0.025 / SCALE, 0.01))
    centre = t1[0, 2] * SCALE - gripper.pad_depth(w1[0] * gripper.max_width)[0]  # the pads' centre height, m
    seated = 0.06 - 0.025 + gripper.pad_depth(0.9 * gripper.max_width)[0]  # the pads' centre 2.5 cm under the top
    assert abs(t1[0, 2] * SCALE - seated) < 1e-3
    assert 0.0 < centre < 0.04 and abs(w1[0] * gripper.max_width - 0.06) < 0.002  # 4 cm + 2 x 1 cm; then closed
    np.testing.assert_allclose(np.r_[t1[1], w1[1]], np.r_[t[1], w[1]], rtol=0, atol=1e-5)  # none between its fingers


def test_a_seat_head_learns_how_deep_the_grasps_hold_the_object_whatever_their_pose_along_the_approach(
        tmp_path, gripper):
    from selgrasp.models.graspnet.frames import between_pads, pad_geometry
    from selgrasp.models.graspnet.generator import _seat
    from selgrasp.models.graspnet.model import SCALE, with_seat_head

    _toy_shards(tmp_path)
    cfg = TrainConfig(steps=200, clouds=4, positives=4, evaluated=8, learning_rate=3e-3, validation=0.0,
                      checkpoint_every=1000)
    plain = GraspNet(TINY, jax.random.key(0))
    grown = with_seat_head(plain, jax.random.key(1))
    assert grown.config.seat_head and plain.seat_head is None and with_seat_head(grown, jax.random.key(2)) is grown
    np.testing.assert_array_equal(np.asarray(grown.eval_head.out.weight), np.asarray(plain.eval_head.out.weight))
    model, log = train(tmp_path, gripper, tmp_path / "ckpt", cfg, dataclasses.replace(TINY, seat_head=True),
                       init=plain)  # the head added to a model without one
    first, last = log["train"][0]["seat"], log["train"][-1]["seat"]
    print("seat loss, first / last:", first, last)
    assert model.seat_head is not None and last < first / 2
    head_only, _ = train(tmp_path, gripper, tmp_path / "ckpt-seat", dataclasses.replace(cfg, steps=20, seat_only=True),
                         dataclasses.replace(TINY, seat_head=True), init=plain)
    headless = eqx.tree_at(lambda m: m.seat_head, head_only, None)
    for a, b in zip(jax.tree_util.tree_leaves(eqx.filter(headless, eqx.is_array)),
                    jax.tree_util.tree_leaves(eqx.filter(plain, eqx.is_array)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))  # all but the seat head as it was
    assert not np.array_equal(np.asarray(head_only.seat_head.out.weight),
                              np.asarray(with_seat_head(plain, jax.random.key(1)).seat_head.out.weight))

    data = np.load(tmp_path / "object_000000.npz")
    points = data["points"][0].astype(np.float32)
    T_wc = data["T_world_camera"][0].astype(np.float64)
    T_canon_camera = canonical_frame(points.astype(np.float64), np.ones(len(points), bool),
                                     T_wc[:3, :3].T @ [0, 0, 1.0])
    T = np.einsum("ij,gjk->gik", T_canon_camera @ np.linalg.inv(T_wc), data["T_world_grasp"][data["success"]][:8])
    R, t = jnp.asarray(T[:, :3, :3], jnp.float32), jnp.asarray(T[:, :3, 3] / SCALE, jnp.float32)
    w = jnp.full(len(T), 0.06 / gripper.max_width)
    cloud = jnp.asarray((points @ T_canon_camera[:3, :3].T + T_canon_camera[:3, 3]) / SCALE, jnp.float32)
    _, _, nearest, centre = between_pads(R, t, w, cloud, pad_geometry(gripper), SCALE)
    label = np.asarray(centre - nearest)
    assert np.all(np.isfinite(label))
    t_seated, _ = _seat(R, t, w, cloud, pad_geometry(gripper), jnp.asarray(label), 0.01)
    np.testing.assert_allclose(np.asarray(t_seated), np.asarray(t), atol=1e-4)  # at its own depth: unmoved
    features = model.encode(cloud[:TINY.points])
    for shift in (-0.015, 0.0, 0.015):  # the same grasp moved along its approach: about the same depth
        depth = jax.vmap(model.seat_depth, in_axes=(None, 0, 0, 0))(features, R, t + shift / SCALE * R[:, :, 2], w)
        assert np.median(np.abs(np.asarray(depth) - label)) * SCALE < 0.01

    generator = GraspNetGenerator(gripper, GraspNetConfig(num_candidates=16, refine_steps=0, seat_depth="learned"),
                                  model)
    up = T_wc[:3, :3].T @ [0.0, 0.0, 1.0]
    grasps = generator(jax.random.key(3), points, np.ones(len(points), bool), support_normal=up)
    assert np.all(np.asarray(grasps.valid)) and np.all(np.isfinite(np.asarray(grasps.poses)))
    with pytest.raises(ValueError, match="seat-depth head"):
        GraspNetGenerator(gripper, GraspNetConfig(seat_depth="learned"), plain)
    assert PipelineConfig.from_dict({"graspnet": {"seat_depth": "learned"}}).graspnet.seat_depth == "learned"
    with pytest.raises(ValueError, match="seat_depth: expected a number or one of"):
        PipelineConfig.from_dict({"graspnet": {"seat_depth": "deep"}})
