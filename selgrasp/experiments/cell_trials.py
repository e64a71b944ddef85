"""Full-cell trials (``cell_trial``): the printer demo (``demo.run_demo``) run as one record, and many of them
over worker processes (``run_cell_trials``), each of which warms the pipeline up first."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..sim.outcomes import Outcome
from ..sim.pool import job_runner
from .demo import NoViewingPose, default_segmentation, run_demo


class CellJob(NamedTuple):
    """One full-cell trial to run: ``cell_trial(*job)``'s arguments (a plain tuple of them works too)."""

    name: str
    seed: int
    variant: str = "full"
    generator: str = "graspnet"
    segmentation: str | None = None
    pose: tuple[float, float, float] | None = None
    overrides: dict | None = None


def cell_trial(name: str, seed: int, variant: str = "full", generator: str = "graspnet",
               segmentation: str | None = None, pose: tuple[float, float, float] | None = None,
               overrides: dict | None = None) -> dict:
    """One full-cell trial (``selgrasp.experiments.demo.run_demo``: the UR5 follows the pipeline's trajectory inside
    the printer, stage 9 by ``generator``, the mask by ``segmentation``, "model" or "truth", default
    ``demo.default_segmentation()``; ``pose``: the object's (x, y, yaw) instead of the seed's; ``overrides``:
    ``PipelineConfig`` fields over the demo's config) as a record: object, seed, variant, generator,
    segmentation, pose and overrides (when given), success, reason (``outcomes.DEMO_OUTCOMES`` or
    "no viewing pose"), planning_s (segmentation and pipeline over the views tried, s), views,
    the executed grasp (``T_base_grasp`` 4x4 m, width m, score; None when none was executed), the funnel
    counts, the stage timings (ms) and stage 13's ``path_rejections`` ({reason: grasps}; empty when it did not
    run)."""
    segmentation = segmentation or default_segmentation()
    trial = trial_fields(CellJob(name, seed, variant, generator, segmentation, pose, overrides))
    try:
        result = run_demo(name, seed=seed, variant=variant, generator=generator, segmentation=segmentation,
                          pose=pose, overrides=overrides)
    except NoViewingPose:
        return _failed(trial, Outcome.NO_VIEWING_POSE)
    trial.update(planning_s=round(result.planning_s, 3), views=result.views)
    timings = {"segmentation": round(result.segmentation_ms, 2)}
    if result.plan is None:
        return _failed(trial, result.reason, timings_ms=timings)
    plan, grasp = result.plan, None
    if result.chosen is not None:
        T = plan.T_base_camera @ plan.grasps.poses[result.chosen]
        grasp = dict(T_base_grasp=np.round(T, 6).tolist(), width=float(plan.grasps.widths[result.chosen]),
                     score=float(plan.grasps.scores[result.chosen]))
    return dict(trial, success=result.success, reason=result.reason, grasp=grasp, counts=plan.counts,
                timings_ms={**timings, **{k: round(v, 2) for k, v in plan.timings_ms.items()}},
                path_rejections=plan.path_rejections)


def trial_fields(job: CellJob) -> dict:
    """The fields of a record that name its trial (pose and overrides only when given)."""
    return dict(object=job.name, seed=job.seed, variant=job.variant, generator=job.generator,
                segmentation=job.segmentation, **({} if job.pose is None else {"pose": list(job.pose)}),
                **({"overrides": job.overrides} if job.overrides else {}))


def _failed(trial: dict, reason: str, **fields) -> dict:
    """A record of a trial that executed nothing and planned no path (``fields`` override the empty ones)."""
    return {**trial, "success": False, "reason": reason, "grasp": None, "counts": {}, "timings_ms": {},
            "path_rejections": {}, **fields}


def _cell_trial(job: CellJob):
    """``cell_trial(*job)``; a trial that raises is a failed record with reason "error" and the exception."""
    try:
        return cell_trial(*job)
    except Exception as e:  # one broken trial must not end a run of hundreds
        return _failed(trial_fields(job), Outcome.ERROR, error=f"{type(e).__name__}: {e}")


def _warm_up() -> None:
    """Load the segmenter and compile the pipeline's kernels for each generator in this process, so that the
    trials' ``planning_s`` times warm runs."""
    from ..config import NAMED_GENERATORS

    for generator in NAMED_GENERATORS:
        run_demo("part3", seed=0, generator=generator, execute=False)


def run_cell_trials(jobs, workers: int = 1, ray: str | None = None):
    """Yield the records of ``cell_trial(*job)`` for every ``job`` (a ``CellJob`` or a tuple of its fields) of
    ``jobs``, in order, run by ``workers`` processes or by a Ray cluster's tasks (``ray``: "local" or an
    address, ``pool.job_runner``), each worker building its own cells and first running ``_warm_up``; a trial
    that raises yields a record with reason "error" and ``error`` (its exception) instead of ending the run."""
    jobs = [CellJob(*j) for j in jobs]
    if not jobs:
        return
    with job_runner(min(workers, len(jobs)), _warm_up, ray=ray) as run:
        yield from run(_cell_trial, jobs)
