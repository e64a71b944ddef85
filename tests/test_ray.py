"""Grasp data on a real local Ray cluster (the ray extra): the shards of a process pool's run of the same seeds,
also when a worker is killed in the middle of a task (Ray runs it again; this process writes each shard once)."""

import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="needs ray (the 'ray' extra)")
pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")

from selgrasp.experiments.grasp_data import GraspDataConfig, make_grasp_data  # noqa: E402

# ray.init starts its daemons with subprocess (fork, then exec at once) after JAX has threads: JAX's warning
# about fork does not apply there
pytestmark = pytest.mark.filterwarnings("ignore:os.fork\\(\\) was called:RuntimeWarning")
CONFIG = GraspDataConfig(views=2, grasps=12)
SEEDS = (4100, 3)  # first seed, objects


def _shards(folder) -> dict:
    return {p.name: dict(np.load(p)) for p in sorted(folder.glob("object_*.npz"))}


def _running_tasks() -> list[int]:
    """The pids of Ray workers running a task now (Ray sets their process title to the task's name)."""
    pids = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and (entry / "cmdline").read_bytes().startswith(b"ray::_ray_task"):
                pids.append(int(entry.name))
        except OSError:  # ended meanwhile
            pass
    return pids


def _kill_a_running_task(stop: threading.Event, killed: list) -> None:
    """SIGKILL the first Ray worker seen running a task, once (no subprocess: this process runs JAX threads)."""
    while not stop.is_set() and not killed:
        if found := _running_tasks():
            os.kill(found[0], signal.SIGKILL)
            killed.append(found[0])
        time.sleep(0.2)


@pytest.fixture
def local_cluster():
    yield
    ray.shutdown()


def test_ray_shards_are_the_pools_even_when_a_worker_dies(tmp_path, local_cluster):
    make_grasp_data(tmp_path / "pool", SEEDS[1], seed=SEEDS[0], config=CONFIG, workers=2)
    stop, killed = threading.Event(), []
    killer = threading.Thread(target=_kill_a_running_task, args=(stop, killed))
    killer.start()
    try:
        summary = make_grasp_data(tmp_path / "ray", SEEDS[1], seed=SEEDS[0], config=CONFIG, workers=2, ray="local")
    finally:
        stop.set()
        killer.join()
    assert killed, "no Ray task was seen running to kill"
    pool, on_ray = _shards(tmp_path / "pool"), _shards(tmp_path / "ray")
    assert summary["objects"] == len(on_ray) == len(pool) == SEEDS[1]
    assert not list((tmp_path / "ray").glob(".*partial*"))  # every shard written whole, once
    for name, arrays in pool.items():
        assert arrays.keys() == on_ray[name].keys()
        for key, value in arrays.items():
            np.testing.assert_array_equal(on_ray[name][key], value, err_msg=f"{name} {key}")


def test_without_the_extra_the_error_names_it(monkeypatch):
    import builtins

    from selgrasp.sim.pool import job_runner

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray":
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ImportError, match=r"ray: needs the ray extra \(pip install 'selgrasp\[ray\]'\)"):
        with job_runner(2, ray="local"):
            pass


def test_a_ray_dataset_is_the_pools(tmp_path, local_cluster):
    """make-dataset's images come back from the tasks and are written here: the same files and annotations."""
    from selgrasp.experiments.dataset import write_dataset

    paths = {executor: write_dataset(tmp_path / executor, per_object=1, seed=5, workers=2, ray=ray_arg)
             for executor, ray_arg in (("pool", None), ("ray", "local"))}
    images = {executor: {p.name: p.read_bytes() for p in (tmp_path / executor / "images").iterdir()}
              for executor in paths}
    assert images["ray"] == images["pool"] and len(images["pool"]) >= 4
    for split in ("train", "val"):
        ray_coco, pool_coco = (json.loads(paths[e][split].read_text()) for e in ("ray", "pool"))
        assert ray_coco["annotations"] == pool_coco["annotations"] and ray_coco["images"] == pool_coco["images"]


def test_a_batch_check_in_ray_tasks_is_one_process_check(tmp_path, local_cluster):
    """``selgrasp check --ray`` (the grasps in tasks of a local cluster) and ``--workers 2`` (processes): the
    verdicts of one process."""
    from conftest import random_poses

    from selgrasp.cli import main

    rng = np.random.default_rng(3)
    np.save(tmp_path / "poses.npy", random_poses(rng, 300, spread=0.25))
    np.save(tmp_path / "points.npy", rng.uniform(-0.05, 0.05, (2000, 3)))
    verdicts = {}
    for name, extra in (("one", []), ("pool", ["--workers", "2"]), ("ray", ["--workers", "2", "--ray"])):
        out = tmp_path / f"{name}.npy"
        assert main(["check", "--poses", str(tmp_path / "poses.npy"), "--points", str(tmp_path / "points.npy"),
                     "--backend", "jax", "--margin", "0.002", "--out", str(out), *extra]) == 0
        verdicts[name] = np.load(out)
    assert 0.05 < verdicts["one"].mean() < 0.95
    np.testing.assert_array_equal(verdicts["pool"], verdicts["one"])
    np.testing.assert_array_equal(verdicts["ray"], verdicts["one"])
