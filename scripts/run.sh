#!/usr/bin/env bash
# The main job: set up .venv, then run the collision benchmark in its quick mode and print its table.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh" warp,dev,bench
exec .venv/bin/python benchmarks/bench_collision.py --quick "$@"
