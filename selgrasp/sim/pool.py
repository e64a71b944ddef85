"""Process pools for the simulation's many independent jobs (trials, shards, images).

Workers are spawned, never forked (the parent runs JAX threads), and each ends itself within a second of its
parent ending: a pool's workers otherwise outlive a parent that is killed (``timeout``, ``kill``, a job
scheduler), idle and holding memory, since nothing tells them that no more work will come.
"""

from __future__ import annotations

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
