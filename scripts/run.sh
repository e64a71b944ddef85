#!/usr/bin/env bash
# The main job: set up .venv, then run `selgrasp plan` on the bundled example scene (a box and a cylinder on a
# table, ray-cast by selgrasp.sim.synthetic), writing grasps, clouds, trajectory, PNGs and report.html to
# results/example/. Extra arguments go to `selgrasp plan` (e.g. --backend jax, --seed 3).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh" warp,sim,dev,bench
example=selgrasp/assets/example
exec .venv/bin/selgrasp plan --rgb $example/rgb.png --depth $example/depth.png --depth-scale 1000 \
  --intrinsics $example/intrinsics.json --mask $example/mask.png --joints $example/joints.json \
  --config $example/config.yaml --out results/example "$@"
