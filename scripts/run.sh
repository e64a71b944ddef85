#!/usr/bin/env bash
# The main job: set up .venv, then run `selgrasp demo`: the paper's experiment in the simulated printer cell
# (MuJoCo, rendered headless with OSMesa): the wrist camera's view, the 13-stage pipeline, the grasp executed by
# the UR5, writing result.json, PNGs and report.html to results/demo/. Extra arguments go to `selgrasp demo`
# (e.g. --object vase --seed 3 --variant stages1-10).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh" warp,sim,dev,bench
exec .venv/bin/selgrasp demo --out results/demo "$@"
