"""Where one warm view's time goes: the planning of one demo, profiled, our functions only.

    python benchmarks/profile_view.py [--object part3] [--seed 0] [--generator graspnet] [--top 30]

Runs the demo up to a planned grasp twice (``run_demo(execute=False)``; the first loads the models and
compiles), profiles the second with cProfile and prints its stage timings, then the ``--top`` functions of
selgrasp by cumulative time with their call counts (``ur5._batched`` and ``check_collisions`` count the
kinematics and collision calls, one JAX dispatch each: on the CPU up to ``ur5.HOST_ROWS`` rows, else on JAX's
default device). A development tool: it writes nothing.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats

import jax

import selgrasp.sim  # noqa: F401  (before mujoco's GL setup)
from selgrasp.backend import resolve_backend
from selgrasp.experiments.demo import run_demo


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--object", default="part3")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--generator", default="graspnet")
    parser.add_argument("--top", type=int, default=30)
    args = parser.parse_args()
    demo = dict(name=args.object, seed=args.seed, generator=args.generator, execute=False)
    run_demo(**demo)
    profile = cProfile.Profile()
    result = profile.runcall(run_demo, **demo)
    print(f"{args.object} seed {args.seed}: {result.reason}, {result.views} views; JAX on {jax.devices()[0]}, "
          f"collision backend {resolve_backend('auto')}")
    if result.plan is not None:
        for name, ms in result.plan.timings_ms.items():
            print(f"  {ms:8.1f} ms  {name}")
        print("  path rejections:", dict(result.plan.path_rejections) or "none")
    text = io.StringIO()
    pstats.Stats(profile, stream=text).sort_stats("cumulative").print_stats("selgrasp", args.top)
    print(text.getvalue().split("\n\n", 2)[-1])


if __name__ == "__main__":
    main()
