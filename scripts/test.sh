#!/usr/bin/env bash
# The test suite: set up .venv, then run the fast tests on 2 workers (GPU tests skip without a CUDA device).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh" warp,sim,dev,bench,torch
exec .venv/bin/python -m pytest -n 2 "$@"
