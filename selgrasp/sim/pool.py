"""Worker pools for the simulation's many independent jobs (trials, shards, images): processes here, or a Ray cluster.

Workers are spawned, never forked (the parent runs JAX threads), and each ends itself within a second of its
parent ending: a pool's workers otherwise outlive a parent that is killed (``timeout``, ``kill``, a job
scheduler), idle and holding memory, since nothing tells them that no more work will come.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor

PARENT_POLL_S = 1.0  # how often a worker looks whether its parent is still there


def process_pool(workers: int, initializer=None, initargs: tuple = ()) -> ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` spawned processes; ``initializer(*initargs)`` (picklable,
    like the jobs) runs once in each. Use as a context manager, or call ``shutdown()``."""
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=_start_worker,
                               initargs=(os.getpid(), initializer, initargs))


def _start_worker(parent: int, initializer, initargs: tuple) -> None:
    threading.Thread(target=_exit_with, args=(parent,), name="selgrasp-parent-watch", daemon=True).start()
    if initializer is not None:
        initializer(*initargs)


def _exit_with(parent: int) -> None:
    while os.getppid() == parent:  # an orphan is adopted by another process
        time.sleep(PARENT_POLL_S)
    os._exit(1)


@contextlib.contextmanager
def job_runner(workers: int, initializer=None, initargs: tuple = (), ray: str | None = None):
    """A ``run(fn, jobs)`` that yields ``fn(job)`` for every job of ``jobs``, in order, as the results come:
    in this process (``workers`` <= 1 and no ``ray``), on ``workers`` spawned processes (``process_pool``), or as
    tasks of a Ray cluster (``ray``: "local" starts one on this machine with ``workers`` CPUs, else the
    address of a running one, "auto" or "host:port"; the ``ray`` extra). ``initializer(*initargs)`` runs once in
    each worker process first (a warm-up). With Ray a task whose worker dies is run again (up to
    ``RAY_RETRIES`` times) and its result yielded once; the caller, which alone writes the records, writes no
    duplicate. ``fn`` and the jobs must be picklable."""
    if ray is not None:
        yield _ray_runner(workers, initializer, initargs, ray)
    elif workers <= 1:
        if initializer is not None:
            initializer(*initargs)
        yield map
    else:
        with process_pool(workers, initializer, initargs) as pool:
            yield pool.map


RAY_RETRIES = 3  # runs of a task whose worker process died, after the first


def _ray_runner(workers: int, initializer, initargs: tuple, address: str):
    try:
        import ray
    except ImportError as err:
        raise ImportError(f"ray: needs the ray extra (pip install 'selgrasp[ray]'): {err}") from None
    if not ray.is_initialized():
        local = address == "local"
        ray.init(address=None if local else address, num_cpus=max(workers, 1) if local else None,
                 include_dashboard=False, log_to_driver=False, configure_logging=False)
    task = ray.remote(max_retries=RAY_RETRIES)(_ray_task)

    def run(fn, jobs):
        refs = [task.remote(fn, job, initializer, initargs) for job in jobs]  # all queued: no worker waits
        for ref in refs:
            yield ray.get(ref)

    return run


_READY: set = set()  # the initializers this (Ray worker) process has run


def _ray_task(fn, job, initializer, initargs):
    key = (initializer, initargs)
    if initializer is not None and key not in _READY:
        initializer(*initargs)
        _READY.add(key)
    return fn(job)
