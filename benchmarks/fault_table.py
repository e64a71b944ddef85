"""Bad inputs and faults as a user meets them (issue 42), each run as its own ``selgrasp`` process: the exit
code, the message, whether a traceback showed and how long the refusal took. Prints the table and writes
``results/faults.json`` and ``results/faults.md``.

    python benchmarks/fault_table.py [--out benchmarks/results]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def scene(folder: Path) -> list[str]:
    subprocess.run([sys.executable, "-m", "selgrasp.cli", "example", "--out", str(folder)], check=True,
                   capture_output=True)
    return ["plan", "--rgb", str(folder / "rgb.png"), "--depth", str(folder / "depth.png"), "--intrinsics",
            str(folder / "intrinsics.json"), "--depth-scale", "1000", "--mask", str(folder / "mask.png")]


def swap(args: list[str], name: str, value: str) -> list[str]:
    args = list(args)
    args[args.index(name) + 1] = value
    return args


def cases(tmp: Path) -> list[tuple[str, list[str]]]:
    plan = scene(tmp / "scene")
    out = ["--out", str(tmp / "out")]
    (tmp / "cut.png").write_bytes((tmp / "scene" / "rgb.png").read_bytes()[:200])
    (tmp / "empty.png").write_bytes(b"")
    K = json.loads((tmp / "scene" / "intrinsics.json").read_text())
    half = np.asarray(K["K"]) / 2
    half[2, 2] = 1.0
    (tmp / "half.json").write_text(json.dumps({"K": half.tolist()}))
    yamls = {"bad YAML": "perception: [1, 2\n", "voxel_size: fast": "perception:\n  voxel_size: fast\n",
             "seed: abc": "seed: abc\n", "num_candidates: '2000'": "generator:\n  num_candidates: '2000'\n",
             "voxel_size: -0.01": "perception:\n  voxel_size: -0.01\n",
             "backend: cuda": "collision:\n  backend: cuda\n", "margin: 0.5": "collision:\n  margin: 0.5\n"}
    found = []
    for k, (name, text) in enumerate(yamls.items()):
        (tmp / f"c{k}.yaml").write_text(text)
        found.append((f"plan --config with {name}", plan + ["--config", str(tmp / f"c{k}.yaml")] + out))
    (tmp / "a_file").write_text("x")
    (tmp / "mine").mkdir()
    (tmp / "mine" / "notes.txt").write_text("the user's own file")
    np.save(tmp / "poses.npy", np.eye(4)[None])
    far = np.zeros((3, 3))
    far[1, 0] = 1e39
    np.save(tmp / "far.npy", far)
    (tmp / "cut.npy").write_bytes((tmp / "poses.npy").read_bytes()[:90])
    check = ["check", "--poses", str(tmp / "poses.npy")]
    found += [
        ("plan with a truncated rgb PNG", swap(plan, "--rgb", str(tmp / "cut.png")) + out),
        ("plan with an empty depth PNG", swap(plan, "--depth", str(tmp / "empty.png")) + out),
        ("plan with intrinsics of half the resolution", swap(plan, "--intrinsics", str(tmp / "half.json")) + out),
        ("plan with depth in mm and --depth-scale 1", swap(plan, "--depth-scale", "1") + out),
        ("plan --out an existing file", plan + ["--out", str(tmp / "a_file")]),
        ("plan --out under a file (no such folder can be made)", plan + ["--out", str(tmp / "a_file" / "out")]),
        ("plan --out a folder of the user's own files", plan + ["--out", str(tmp / "mine")]),
        ("plan --server where none listens", plan + out + ["--server", "http://127.0.0.1:9"]),
        ("check with a point at 1e39 (inf in float32)", check + ["--points", str(tmp / "far.npy"), "--out",
                                                                 str(tmp / "v.npy")]),
        ("check with a truncated .npy", check + ["--points", str(tmp / "cut.npy"), "--out", str(tmp / "v.npy")]),
        ("check --out an existing folder", check + ["--points", str(tmp / "poses.npy"), "--out", str(tmp)]),
        ("ablation into a folder another run holds", ["ablation", "--objects", "vase", "--trials", "1", "--out",
                                                      str(tmp / "held")]),
        ("make-grasp-data --out an existing file", ["make-grasp-data", "--objects", "1", "--out", str(tmp / "a_file")]),
    ]
    return found


HOLDER = "import sys, time; from selgrasp.run_folders import locked\nwith locked(sys.argv[1], 'ablation'):\n" \
         "    print('held', flush=True); time.sleep(600)"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(Path(tmp) / "held")], stdout=subprocess.PIPE,
                                  text=True)
        holder.stdout.readline()
        for name, command in cases(Path(tmp)):
            start = time.perf_counter()
            run = subprocess.run([sys.executable, "-m", "selgrasp.cli", *command], capture_output=True, text=True)
            seconds = time.perf_counter() - start
            lines = [line for line in run.stderr.splitlines() if line.startswith("selgrasp: error: ")]
            message = lines[-1].removeprefix("selgrasp: error: ").replace(tmp, "<tmp>") if lines else ""
            rows.append(dict(case=name, exit_code=run.returncode, seconds=round(seconds, 2),
                             traceback="Traceback" in run.stderr, message=message))
            print(f"{run.returncode}  {seconds:5.1f} s  {name}: {message[:110]}", flush=True)
        holder.kill()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "faults.json").write_text(json.dumps(rows, indent=1))
    table = ["| case | exit code | seconds | message |", "|---|---:|---:|---|"]
    table += [f"| {r['case']} | {r['exit_code']} | {r['seconds']:.1f} | {r['message'].replace('|', '/')} |"
              for r in rows]
    (args.out / "faults.md").write_text("\n".join(table) + "\n")
    print(f"{sum(r['traceback'] for r in rows)} tracebacks, {sum(r['exit_code'] == 0 for r in rows)} accepted; "
          f"wrote {args.out}/faults.json and faults.md")


if __name__ == "__main__":
    main()
