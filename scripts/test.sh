#!/usr/bin/env bash
# The test suite: set up .venv, then run the fast tests on 2 workers (GPU tests skip without a CUDA device).
# torch's CUDA build takes about 5.5 GB: on a disk without that room the suite runs without it, and the tests
# of the Mask R-CNN segmenter skip, naming the torch extra.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh" warp,sim,serve,dev,bench,meshes,ray
if room_for warp,sim,serve,dev,bench,meshes,ray,torch; then
  source "$root/scripts/setup.sh" warp,sim,serve,dev,bench,meshes,ray,torch
else
  echo "test: WARNING: too little disk for the torch extra; the Mask R-CNN tests will skip"
fi
exec .venv/bin/python -m pytest -n 2 "$@"
