"""The paper's ablation (Table I, Fig. 9) in the simulated cell: ``selgrasp ablation``.

For each object and seed 0..trials-1 (the object's place and yaw on the bed come from the seed, the same for
every variant and generator), one ``cell_trials.cell_trial`` per variant (``demo.VARIANTS``: stages 1-6, best
score; stages 1-10, plus the score and orientation filters; full, plus the collision checks) and generator.
Records go to ``out/records.jsonl`` as they finish, so a rerun skips the finished trials. The summary,
``out/ablation.json``, is shaped ``{variant: {"overall": rate, "per_object": {object: rate}, "trials": n}}``
for the first generator, with ``overall_ci`` / ``per_object_ci`` (Wilson 95 %) and ``reasons`` (outcome
counts); ``out/by_generator.json`` holds ``{generator: that summary}``; ``out/ablation.png`` is the Fig.
9-style bar chart.
"""

from __future__ import annotations

import json
import logging
from collections import Counter
from pathlib import Path

import numpy as np

from ..config import COMBINED_GENERATORS, NAMED_GENERATORS, PipelineConfig
from ..run_folders import RecordWriter, locking, read_records
from ..sim.objects import OBJECTS
from .cell_trials import CellJob, run_cell_trials, trial_fields
from .demo import VARIANTS, default_segmentation
from .eval_generator import wilson


def record_key(record: dict) -> tuple:
    """The job a record answers: object, seed, variant, generator, pose (() when at the seed's random one)."""
    return record["object"], record["seed"], record["variant"], record["generator"], tuple(record.get("pose") or ())


def _job_key(job: CellJob) -> tuple:
    return record_key(trial_fields(job))  # the key its record will have


def _made_with(segmentation, overrides) -> dict:
    return {"segmentation": segmentation, "overrides": overrides or None}


def run_records(jobs, log, workers: int = 1, progress=None, ray: str | None = None) -> list[dict]:
    """The records of the cell-trial ``jobs`` (``cell_trials.CellJob`` or tuples of its fields; a job without
    a segmentation gets ``demo.default_segmentation()``, decided once here), those already in the JSON-lines
    file ``log`` read from it, the rest run by ``workers`` processes (or a Ray cluster's tasks: ``ray``, see
    ``pool.job_runner``) and appended to it, by this process alone, as each finishes (so a rerun resumes; one
    whose records were made with another segmentation or other config overrides is refused); ``progress`` is
    called with each new record."""
    segmentation = default_segmentation()
    jobs = [CellJob(*job) for job in jobs]
    jobs = [job._replace(segmentation=job.segmentation or segmentation) for job in jobs]
    log = Path(log)
    records = _unique(read_records(log, check=_whole_record), log)
    wanted = {_job_key(job): _made_with(job.segmentation, json.loads(json.dumps(job.overrides))) for job in jobs}
    if other := [r for r in records if record_key(r) in wanted
                 and _made_with(r.get("segmentation"), r.get("overrides")) != wanted[record_key(r)]]:
        raise ValueError(f"{log}: {len(other)} of its records were made with "
                         f"{_made_with(other[0].get('segmentation'), other[0].get('overrides'))}, these trials "
                         f"with {wanted[record_key(other[0])]} (torch, the segmenter's weights or --config changed?): "
                         "remove those records or write to another folder")
    done = {record_key(r) for r in records}
    with RecordWriter(log) as writer:
        for record in run_cell_trials([job for job in jobs if _job_key(job) not in done], workers, ray):
            writer.write(record)
            records.append(record)
            if progress:
                progress(record)
    return [r for r in records if record_key(r) in wanted]


def _unique(records: list[dict], log: Path) -> list[dict]:
    """``records`` with each trial once (the first record of it): a log that two unlocked runs wrote into
    holds some twice, and counting both would double them in every summary."""
    first = {}
    for record in records:
        first.setdefault(record_key(record), record)
    if len(first) < len(records):
        logging.getLogger("selgrasp").warning("%s: %d records repeat a trial already recorded; each counted once",
                                              log, len(records) - len(first))
    return list(first.values())


def _whole_record(record: dict) -> None:
    """``KeyError`` unless ``record`` has what the summaries read."""
    record_key(record), record["success"], record["reason"]


def summarise(records: list[dict], variants=VARIANTS) -> dict:
    """``{variant: {"overall", "overall_ci", "per_object", "per_object_ci", "trials", "reasons"}}`` of the
    cell-trial ``records`` of one generator (rates are fractions of trials that succeeded)."""
    summary = {}
    for variant in variants:
        mine = [r for r in records if r["variant"] == variant]
        objects = [o for o in OBJECTS if any(r["object"] == o for r in mine)]
        held = {o: [r["success"] for r in mine if r["object"] == o] for o in objects}
        wins = sum(r["success"] for r in mine)
        summary[variant] = dict(
            overall=wins / len(mine) if mine else 0.0, overall_ci=wilson(wins, len(mine)),
            per_object={o: float(np.mean(h)) for o, h in held.items()},
            per_object_ci={o: wilson(sum(h), len(h)) for o, h in held.items()}, trials=len(mine),
            reasons=dict(Counter(r["reason"] for r in mine).most_common()))
    return summary


@locking("out", "ablation")
def run_ablation(objects, trials, out, generators=("graspnet",), variants=("stages1-6", "stages1-10", "full"),
                 workers: int = 1, progress=None, overrides: dict | None = None, ray: str | None = None) -> dict:
    """Run (or finish) the ablation into ``out`` (see the module docstring); returns ``{generator: summary}``
    (the first generator's is ``out/ablation.json``). ``objects``: names from ``OBJECTS``; ``trials``: seeds per
    object (0..trials-1), or a list of the seeds; ``generators``: stage 9's names (``config.NAMED_GENERATORS``
    or ``COMBINED_GENERATORS``);
    ``progress``: called with each new record; ``overrides``: ``PipelineConfig`` fields over the demo's config
    in every trial (``demo.run_demo``; kept in the records); ``ray``: run the trials on a Ray cluster ("local"
    or an address; ``pool.job_runner``) instead of ``workers`` processes."""
    PipelineConfig.from_dict(overrides or {})  # unknown keys fail here, not in every trial
    seeds = list(range(trials)) if isinstance(trials, int) else [int(s) for s in trials]
    if not seeds or min(seeds) < 0:
        raise ValueError(f"trials: expected >= 1 or a list of seeds >= 0, got {trials}")
    if unknown := [o for o in objects if o not in OBJECTS]:
        raise ValueError(f"objects: {unknown} are not among {list(OBJECTS)}")
    if unknown := [g for g in generators if g not in NAMED_GENERATORS + COMBINED_GENERATORS]:
        raise ValueError(f"generators: {unknown} are not among {list(NAMED_GENERATORS + COMBINED_GENERATORS)}")
    if unknown := [v for v in variants if v not in VARIANTS]:
        raise ValueError(f"variants: {unknown} are not among {list(VARIANTS)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [CellJob(o, seed, v, g, overrides=overrides)
            for g in generators for v in variants for o in objects for seed in seeds]
    records = run_records(jobs, out / "records.jsonl", workers, progress, ray)
    by_generator = {g: summarise([r for r in records if r["generator"] == g], variants) for g in generators}
    (out / "ablation.json").write_text(json.dumps(by_generator[generators[0]], indent=1))
    (out / "by_generator.json").write_text(json.dumps(by_generator, indent=1))
    ablation_figure(by_generator, out / "ablation.png")
    return by_generator


def ablation_figure(by_generator: dict, path) -> Path:
    """Per-object success of each variant (Fig. 9 of the paper), one panel per generator, Wilson intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(by_generator), figsize=(6 * len(by_generator), 3.6), squeeze=False)
    for ax, (generator, summary) in zip(axes[0], by_generator.items(), strict=True):
        variants = list(summary)
        width = 0.8 / max(len(variants), 1)
        for k, variant in enumerate(variants):
            objects = [*summary[variant]["per_object"], "overall"]
            rates = np.array([*summary[variant]["per_object"].values(), summary[variant]["overall"]])
            ci = np.array([*summary[variant]["per_object_ci"].values(), summary[variant]["overall_ci"]])
            x = np.arange(len(objects)) + (k - (len(variants) - 1) / 2) * width
            ax.bar(x, rates, width, label=variant, yerr=np.abs(ci.reshape(-1, 2).T - rates), capsize=2)
            ax.set_xticks(np.arange(len(objects)), objects, rotation=30, fontsize=8)
        ax.set_ylim(0, 1.05)
        ax.set_title(f"success in the simulated cell ({generator})", fontsize=9)
        ax.set_ylabel("success rate")
        ax.legend(fontsize=8)
    path = Path(path)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return path
