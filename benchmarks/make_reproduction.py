"""Write docs/REPRODUCTION.md: each of the paper's tables and figures next to ours, from the measured runs.

    python benchmarks/make_reproduction.py [--results benchmarks/results] [--out docs]

Reads (what is missing is reported as missing, never invented; each records.jsonl may be kept gzipped, as
records.jsonl.gz, the way the repository keeps them):
  results/ablation/records.jsonl         `selgrasp ablation --out results/ablation` (Table I, Fig. 9, Fig. 11)
  results/ablation-*/records.jsonl       the same trials on another machine or with other versions (its
                                         folder's README.md says what differed)
  results/every-side/records.jsonl       the ablation with benchmarks/configs/approach-every-side.yaml
  results/orientation-filter-*.json      benchmarks/bench_orientation_filter.py (what stage 10 removes)
  results/repeatability/records.jsonl    benchmarks/bench_repeatability.py (Fig. 12)
  results/cell-timing-*.json             benchmarks/bench_cell_timing.py, one per device (Fig. 10)
  results/collision-*.json               benchmarks/bench_collision.py, one per device (Fig. 7)
Writes docs/REPRODUCTION.md and docs/figures/{ablation,budget,collision,repeatability}.png.
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import time
from pathlib import Path

import numpy as np
from bench_repeatability import POSES  # noqa: E402
from bench_repeatability import figure as repeatability_figure  # noqa: E402
from bench_repeatability import summarise as summarise_repeatability  # noqa: E402

from selgrasp.config import NAMED_GENERATORS  # noqa: E402
from selgrasp.experiments.ablation import ablation_figure, record_key, summarise  # noqa: E402
from selgrasp.experiments.demo import VARIANTS  # noqa: E402
from selgrasp.sim.objects import OBJECTS  # noqa: E402

PAPER_TABLE_I = {"stages1-6": 0.07, "stages1-10": 0.15, "full": 0.62}  # FACTS.md: real robot, 6 objects x 20
ORDER = ("stages1-6", "stages1-10", "full")
BUDGETS_S = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 10.0)


def _records(path: Path) -> list[dict]:
    """The JSON lines of ``path`` (or of ``path``.gz, where only that is there); records before b5fd3f1 said
    "no safe path" also for a held object with no straight retreat out of the printer (those have an executed
    grasp): named "no retreat path" here, as the demo now does."""
    packed = path.with_name(path.name + ".gz")
    text = path.read_text() if path.is_file() else gzip.decompress(packed.read_bytes()).decode() if packed.is_file() \
        else ""
    records = [json.loads(line) for line in text.splitlines() if line]
    return [dict(r, reason="no retreat path") if r["reason"] == "no safe path" and r.get("grasp") else r
            for r in records]


def _pct(rate: float) -> str:
    return f"{100 * rate:.0f} %"


def _ci(ci) -> str:
    return f"{100 * ci[0]:.0f}-{100 * ci[1]:.0f} %"


def table_one(records: list[dict], figures: Path) -> list[str]:
    generators = [g for g in NAMED_GENERATORS[::-1] if any(r["generator"] == g for r in records)]
    if not generators:
        return ["*Not measured yet: run `selgrasp ablation --objects all --trials 20 --generators "
                "graspnet,antipodal --out benchmarks/results/ablation`.*"]
    by_generator = {g: summarise([r for r in records if r["generator"] == g],
                                 [v for v in ORDER if any(r["variant"] == v for r in records)]) for g in generators}
    ablation_figure(by_generator, figures / "ablation.png")
    lines = ["| variant | paper (real robot) | " + " | ".join(f"ours, {g} (95 % CI, trials)" for g in generators)
             + " |", "|---|---:|" + "---:|" * len(generators)]
    for v in ORDER:
        cells = [f"{_pct(s[v]['overall'])} ({_ci(s[v]['overall_ci'])}, {s[v]['trials']})" if v in s else "-"
                 for s in by_generator.values()]
        lines.append(f"| {v} | {_pct(PAPER_TABLE_I[v])} | " + " | ".join(cells) + " |")
    lines += ["", "Per object (success rate of each variant; the paper's Fig. 9):", ""]
    for g, s in by_generator.items():
        lines += [f"*{g}*", "", "| variant | " + " | ".join(OBJECTS) + " |", "|---|" + "---:|" * len(OBJECTS)]
        for v, row in s.items():
            lines.append(f"| {v} | " + " | ".join(f"{row['per_object'].get(o, float('nan')):.2f}" for o in OBJECTS)
                         + " |")
        lines += ["", "Outcomes: " + "; ".join(f"{v}: " + ", ".join(f"{k} {n}" for k, n in row["reasons"].items())
                                                 for v, row in s.items()), ""]
    lines.append("![Fig. 9-style per-object success](figures/ablation.png)")
    return lines


def sign_test(a: int, b: int) -> float:
    """Two-sided exact sign test (McNemar's, exact) of ``a`` against ``b`` discordant pairs."""
    n = a + b
    return min(1.0, 2 * sum(math.comb(n, k) for k in range(min(a, b) + 1)) / 2**n) if n else 1.0


def stage_ten(records: list[dict]) -> list[str]:
    """What the orientation filter (stage 10) changed: over the full pipeline's records (each holds the counts
    of the view it ended on), how many grasps scored > 0.8 and how many of those it rejected; and in how many
    scenes stages 1-6 and 1-10 executed different grasps (and how those ended)."""
    lines = []
    for g in [g for g in NAMED_GENERATORS[::-1] if any(r["generator"] == g for r in records)]:
        counts = [r["counts"] for r in records if r["generator"] == g and r["variant"] == "full" and r.get("counts")]
        generated, scored, kept = (sum(c.get(k, 0) for c in counts)
                                   for k in ("grasps_generated", "grasps_score", "grasps_orientation"))
        picks = {v: {(r["object"], r["seed"]): r for r in records if r["generator"] == g and r["variant"] == v}
                 for v in ("stages1-6", "stages1-10")}
        differ = [k for k, r in picks["stages1-6"].items() if k in picks["stages1-10"]
                  and (r.get("grasp") or {}).get("T_base_grasp")
                  != (picks["stages1-10"][k].get("grasp") or {}).get("T_base_grasp")]
        held = {v: sum(picks[v][k]["success"] for k in differ) for v in picks}
        only = [sum(r["success"] and not picks[other][k]["success"] for k, r in picks[v].items()
                    if k in picks[other]) for v, other in (("stages1-6", "stages1-10"), ("stages1-10", "stages1-6"))]
        lines.append(f"- {g}: of the {generated:,} grasps generated in the last view of {len(counts)} "
                     f"full-pipeline trials, {scored:,} scored > 0.8 and the orientation filter rejected "
                     f"{scored - kept:,} of those ({100 * (scored - kept) / max(scored, 1):.1f} %); stages 1-6 "
                     f"and 1-10 executed different grasps in {len(differ)} of {len(picks['stages1-6'])} scenes "
                     f"(held there: 1-6 {held['stages1-6']}, 1-10 {held['stages1-10']}); scenes only 1-6 / only "
                     f"1-10 succeeded in: {only[0]} / {only[1]} (sign test p = {sign_test(*only):.2g})")
    return lines or ["*Not measured yet (needs the ablation's records).*"]


def every_side(records: list[dict]) -> list[str]:
    """The ablation with approaches from every side (``results/every-side/records.jsonl``, made with
    ``benchmarks/configs/approach-every-side.yaml``): each variant's success and outcomes, and stage 10's counts."""
    if not records:
        return ["*Not measured yet: run the command in `benchmarks/configs/approach-every-side.yaml`.*"]
    lines = ["| generator | variant | success (95 % CI, trials) | outcomes |", "|---|---|---:|---|"]
    for g in [g for g in NAMED_GENERATORS[::-1] if any(r["generator"] == g for r in records)]:
        summary = summarise([r for r in records if r["generator"] == g],
                            [v for v in ORDER if any(r["variant"] == v for r in records)])
        for v, row in summary.items():
            lines.append(f"| {g} | {v} | {_pct(row['overall'])} ({_ci(row['overall_ci'])}, {row['trials']}) | "
                         + ", ".join(f"{k} {n}" for k, n in row["reasons"].items()) + " |")
    return [*lines, "", *stage_ten(records)]


def filter_reach(results: Path) -> list[str]:
    """``results/orientation-filter-*.json`` (``bench_orientation_filter.py``): of the grasps scoring > 0.8,
    how many stage 10 kept and rejected, and how many of each the arm could reach."""
    lines = []
    for path in sorted(results.glob("orientation-filter-*.json")):
        run = json.loads(path.read_text())
        t = run["total"]
        lines.append(f"- `{path.stem.removeprefix('orientation-filter-')}` ({len(run['views'])} views): kept "
                     f"{t['kept']:,} ({t['kept_reachable']:,} reachable), rejected {t['rejected']:,} "
                     f"({t['rejected_reachable']:,} reachable)")
    return lines or ["*Not measured yet: run benchmarks/bench_orientation_filter.py.*"]


def other_runs(results: Path) -> list[str]:
    """The same trials measured elsewhere or with other versions (``results/ablation-*/records.jsonl``, what
    differed in their README.md): how much a machine or a version changes."""
    main = {record_key(r): r for r in _records(results / "ablation" / "records.jsonl")}
    lines = []
    for path in sorted({p.parent / "records.jsonl" for p in results.glob("ablation-*/records.jsonl*")}):
        note = _note(path)
        for (g, v), group in _groups(_records(path)).items():
            mine = [r for r in group if record_key(r) in main]
            changed = sum(r["reason"] != main[record_key(r)]["reason"] for r in mine)
            lines.append(f"- `{path.parent.name}`{note} {g} {v}, {len(group)} trials: "
                         f"{_pct(np.mean([r['success'] for r in group]))} "
                         f"(the same trial's outcome differs from the table's in {changed} of {len(mine)})")
    return lines


def _note(records_path: Path) -> str:
    """What the run's folder README.md says differed, as ": <text>", or "" without one."""
    note = records_path.with_name("README.md")
    return f": {note.read_text().strip()}" if note.is_file() else ""


def _groups(records: list[dict]) -> dict:
    groups = {}
    for r in records:
        groups.setdefault((r["generator"], r["variant"]), []).append(r)
    return groups


def budget_curve(records: list[dict], figures: Path) -> list[str]:
    """Fig. 11: a trial counts as a success within budget B when it succeeded and its planning (segmentation
    and pipeline, over every view it needed) took at most B seconds."""
    full = [r for r in records if r["variant"] == "full" and "planning_s" in r]
    if not full:
        return ["*Not measured yet (needs the ablation's full-pipeline records).*"]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    generators = [g for g in NAMED_GENERATORS[::-1] if any(r["generator"] == g for r in full)]
    fig, axes = plt.subplots(1, len(generators), figsize=(6 * len(generators), 3.4), squeeze=False)
    lines = ["| generator | object | " + " | ".join(f"<= {b:g} s" for b in BUDGETS_S) + " |",
             "|---|---|" + "---:|" * len(BUDGETS_S)]
    grid = np.linspace(0, max(BUDGETS_S), 200)
    for ax, g in zip(axes[0], generators, strict=True):
        for obj in [*OBJECTS, "all"]:
            mine = [r for r in full if r["generator"] == g and obj in (r["object"], "all")]
            if not mine:
                continue
            won = np.array([r["planning_s"] for r in mine if r["success"]])
            rate = [(won <= b).sum() / len(mine) for b in BUDGETS_S]
            lines.append(f"| {g} | {obj} | " + " | ".join(f"{x:.2f}" for x in rate) + " |")
            ax.plot(grid, [(won <= b).sum() / len(mine) for b in grid], label=obj, lw=2.5 if obj == "all" else 1)
        ax.set_xlabel("time budget for planning (s)")
        ax.set_ylabel("success rate")
        ax.set_title(f"success within a time budget ({g})", fontsize=9)
        ax.legend(fontsize=7)
    fig.savefig(figures / "budget.png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    return [*lines, "", "![success vs time budget](figures/budget.png)"]


def timing_tables(results: Path) -> list[str]:
    lines = []
    for path in sorted(results.glob("cell-timing-*.json")):
        data = json.loads(path.read_text())
        header, table = path.with_suffix(".md").read_text().split("\n\n", 1)  # device, date, backend, versions
        figure = f"![time per view by stage, {data['device']}](../benchmarks/results/{path.stem}.png)"
        lines += [f"**{data['device']}** (`{path.name}`): " + header.removeprefix(f"Device: {data['device']}; "), "",
                  table.strip(), "", figure, ""]
    return lines or ["*Not measured yet: run benchmarks/bench_cell_timing.py.*"]


def collision_figure(results: Path, figures: Path) -> list[str]:
    """Fig. 7: time per grasp vs scene points, our batched kernels and the per-grasp methods."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for p in sorted(results.glob("collision-*.json")) for r in json.loads(p.read_text())]
    if not rows:
        return ["*Not measured yet: run benchmarks/bench_collision.py.*"]
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    lines = ["| device | method | ms per grasp at 1 000 | 10 000 | 100 000 points |", "|---|---|---:|---:|---:|"]
    for device in dict.fromkeys(r["device"] for r in rows):
        for method in dict.fromkeys(r["method"] for r in rows if r["device"] == device):
            per = {}  # N -> (ms per grasp, G, extrapolated): the most grasps measured, else extrapolated
            for r in sorted((r for r in rows if r["device"] == device and r["method"] == method),
                            key=lambda r: (not r["extrapolated"], r["G"])):
                per[r["N"]] = (1e3 * r["run_s"] / r["G"], r["G"], r["extrapolated"])
            points = sorted((n, v[0]) for n, v in per.items())
            ax.loglog(*zip(*points, strict=True), marker="o", label=f"{method} ({device[:16]})")
            lines.append(f"| {device} | {method} | " + " | ".join(
                f"{per[n][0]:.3g} (G {per[n][1]}{', extrapolated' if per[n][2] else ''})" if n in per else "-"
                for n in (1000, 10000, 100000)) + " |")
    ax.loglog([10000], [800.0], "k*", markersize=12, label="paper: 0.8 s per grasp at 10 000 points")
    ax.set_xlabel("scene points")
    ax.set_ylabel("ms per grasp")
    ax.legend(fontsize=6)
    fig.savefig(figures / "collision.png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    return [*lines, "", "![collision time per grasp vs points](figures/collision.png)"]


def repeatability(records: list[dict], figures: Path) -> list[str]:
    if not records:
        return ["*Not measured yet: run benchmarks/bench_repeatability.py --out "
                "benchmarks/results/repeatability.*"]
    summary = summarise_repeatability(records)
    repeatability_figure(summary, figures / "repeatability.png")
    heads = [f"pose {n} (x, y, yaw) = {tuple(round(float(x), 2) for x in p)}" for n, p in POSES.items()]
    lines = ["| object | " + " | ".join(heads) + " |", "|---|" + "---:|" * len(POSES)]
    for obj, poses in summary.items():
        lines.append(f"| {obj} | " + " | ".join(
            f"{poses[n]['rate']:.2f} ({_ci(poses[n]['ci'])}, {poses[n]['attempts']})" if n in poses else "-"
            for n in POSES) + " |")
    return [*lines, "", "![repeatability](figures/repeatability.png)"]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--results", default=str(Path(__file__).parent / "results"))
    parser.add_argument("--out", default=str(Path(__file__).parents[1] / "docs"))
    args = parser.parse_args()
    results, out = Path(args.results), Path(args.out)
    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    ablation = _records(results / "ablation" / "records.jsonl")
    every = _records(results / "every-side" / "records.jsonl")
    seeds = sorted({r["seed"] for r in ablation})
    template = (Path(__file__).parent / "reproduction_template.md").read_text()
    text = template.format(
        date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), trials=len(ablation),
        seeds=f"{seeds[0]}..{seeds[-1]}" if seeds else "none", variants=", ".join(VARIANTS),
        table_one="\n".join(table_one(ablation, figures)), stage_ten="\n".join(stage_ten(ablation)),
        every_side="\n".join(every_side(every)), every_side_trials=len(every),
        filter_reach="\n".join(filter_reach(results)),
        other_runs="\n".join(other_runs(results)) or "none",
        collision="\n".join(collision_figure(results, figures)),
        timing="\n".join(timing_tables(results)), budget="\n".join(budget_curve(ablation, figures)),
        repeatability="\n".join(repeatability(_records(results / "repeatability" / "records.jsonl"), figures)))
    (out / "REPRODUCTION.md").write_text(text)
    print(f"wrote {out / 'REPRODUCTION.md'} and {figures}/")


if __name__ == "__main__":
    main()
