"""Grasp data on a real local Ray cluster (the ray extra): the shards of a process pool's run of the same seeds,
also when a worker is killed in the middle of a task (Ray runs it again; this process writes each shard once)."""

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
