"""``check_collisions`` over many grasps as tasks (``selgrasp check --workers N [--ray [ADDRESS]]``): the grasps
split into ``TASKS_PER_WORKER`` tasks per worker (so that a slow one leaves no worker idle for long), each
checking its share against the whole cloud in a worker process or a Ray task (``sim.pool.job_runner``)."""

from __future__ import annotations

import numpy as np

from .kernels.collision import check_collisions
from .robot.grippers import load_gripper
from .sim.pool import job_runner

TASKS_PER_WORKER = 4


def check_in_tasks(poses: np.ndarray, points: np.ndarray, gripper: str, widths: np.ndarray | None = None,
                   margin: float = 0.0, backend: str = "auto", workers: int = 2, ray: str | None = None) -> np.ndarray:
    """``check_collisions(poses (G, 4, 4), points (N, 3), load_gripper(gripper), widths (G,) or None, margin m,
    backend)``, the grasps split over ``workers`` processes or a Ray cluster's tasks (``ray``: "local" or an
    address); ``gripper``: a built-in name or a gripper file every worker can read. Returns ``(G,)`` bool,
    the one-process verdicts."""
    chunks = np.array_split(np.arange(len(poses)), max(1, min(len(poses), TASKS_PER_WORKER * max(workers, 1))))
    jobs = [(poses[rows], points, gripper, None if widths is None else widths[rows], margin, backend)
            for rows in chunks]
    with job_runner(workers, ray=ray) as run:
        return np.concatenate([np.zeros(0, bool), *run(_check_chunk, jobs)])


def _check_chunk(job) -> np.ndarray:
    poses, points, gripper, widths, margin, backend = job
    return check_collisions(poses, points, load_gripper(gripper), widths, margin, backend)
