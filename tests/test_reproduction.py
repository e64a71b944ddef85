"""benchmarks/make_reproduction.py: docs/REPRODUCTION.md from records, and what is missing said to be missing."""

import gzip
import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("mujoco", reason="needs mujoco (the 'sim' extra)")
pytest.importorskip("matplotlib", reason="needs matplotlib (the figures)")
sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))

import make_reproduction  # noqa: E402
from bench_repeatability import POSES  # noqa: E402


def _write(path: Path, records) -> None:
    """JSON lines at ``path``, gzipped when its name ends in .gz (as the repository keeps its records)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    text = "".join(json.dumps(r) + "\n" for r in records)
    if path.suffix == ".gz":
        path.write_bytes(gzip.compress(text.encode()))
    else:
        path.write_text(text)


def test_the_report_is_made_from_the_records(tmp_path, monkeypatch):
    results = tmp_path / "results"
    trial = dict(object="vase", generator="graspnet", planning_s=1.2)
    _write(results / "ablation" / "records.jsonl",
           [dict(trial, seed=s, variant=v, success=(v == "full" and s == 0), reason="held" if v == "full" and s == 0
                 else "robot hit the printer", grasp=dict(T_base_grasp=[[float(s == 1 and v == "stages1-10")]]),
                 counts=dict(grasps_generated=1000, grasps_score=10, grasps_orientation=9))
            for s in range(2) for v in ("stages1-6", "stages1-10", "full")])
    pose = list(POSES["centre"])
    _write(results / "repeatability" / "records.jsonl",
           [dict(trial, seed=s, variant="full", pose=pose, success=s < 2, reason="held" if s < 2 else "dropped")
            for s in range(3)])
    _write(results / "ablation-other-cpu" / "records.jsonl",  # the table's vase seed 0 full trial, now dropped
           [dict(trial, seed=0, variant="full", success=False, reason="dropped")])
    (results / "ablation-other-cpu" / "README.md").write_text("another CPU.")
    _write(results / "every-side" / "records.jsonl.gz",
           [dict(trial, generator="antipodal", seed=s, variant=v, success=v != "stages1-6",
                 reason="robot hit the printer" if v == "stages1-6" else "held", grasp=None, counts={})
            for s in range(2) for v in ("stages1-6", "stages1-10")])
    monkeypatch.setattr(sys, "argv", ["make_reproduction.py", "--results", str(results), "--out",
                                      str(tmp_path / "docs")])
    (results / "orientation-filter-antipodal.json").write_text(json.dumps(dict(views=[{}, {}], total=dict(
        kept=5, kept_reachable=5, rejected=1200, rejected_reachable=3))))
    make_reproduction.main()
    text = (tmp_path / "docs" / "REPRODUCTION.md").read_text()
    assert "| full | 62 % | 50 % (" in text and "| stages1-6 | 7 % | 0 % (" in text  # ours next to the paper's
    assert "| vase | 0.67 (" in text  # repeatability: 2 of 3 at the centre pose
    assert "Not measured yet: run benchmarks/bench_cell_timing.py" in text  # no timing JSON was given
    assert "6 cell trials" in text
    assert ("of the 2,000 grasps generated in the last view of 2 full-pipeline trials, 20 scored > 0.8 and the "
            "orientation filter rejected 2 of those (10.0 %); stages 1-6 and 1-10 executed different grasps in 1 "
            "of 2 scenes (held there: 1-6 0, 1-10 0); scenes only 1-6 / only 1-10 succeeded in: 0 / 0 (sign test "
            "p = 1)") in text
    assert make_reproduction.sign_test(0, 8) == pytest.approx(2 / 2**8) and make_reproduction.sign_test(3, 1) == 0.625
    assert "| antipodal | stages1-6 | 0 % (0-66 %, 2) | robot hit the printer 2 |" in text  # every-side run
    assert "| antipodal | stages1-10 | 100 % (34-100 %, 2) | held 2 |" in text
    assert "- `antipodal` (2 views): kept 5 (5 reachable), rejected 1,200 (3 reachable)" in text
    assert ("- `ablation-other-cpu`: another CPU. graspnet full, 1 trials: 0 % (the same trial's outcome differs "
            "from the table's in 1 of 1)") in text
    for name in ("ablation", "budget", "repeatability"):
        assert (tmp_path / "docs" / "figures" / f"{name}.png").stat().st_size > 0
