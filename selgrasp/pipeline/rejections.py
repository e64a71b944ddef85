"""Why candidates were rejected, stage by stage (``PlanResult.rejections``, summary.json, the CLI's "no grasp").

Each stage's candidates are counted once, by the first test they fail, in the order the tests are listed;
a stage's counts add up to the candidates it rejected.
"""

from __future__ import annotations

import numpy as np

from ..types import GENERATOR_REJECTIONS, Grasps


def first_failures(among: np.ndarray, tests: list[tuple[str, np.ndarray]]) -> dict[str, int]:
    """``{reason: count}`` over the candidates ``among (G,) bool``, each counted under the first of ``tests``
    (``(reason, passes (G,) bool)``) it fails; reasons no candidate failed are left out."""
    left = np.asarray(among, bool).copy()
    counts = {}
    for reason, passes in tests:
        failed = left & ~np.asarray(passes, bool)
        if failed.any():
            counts[reason] = int(failed.sum())
        left &= ~failed
    return counts


def generation(grasps: Grasps) -> dict[str, int]:
    """Stage 9: the generator's own reasons (``Grasps.rejected``), or one count of the invalid slots."""
    invalid = ~np.asarray(grasps.valid, bool)
    if grasps.rejected is None:
        return {"not generated": int(invalid.sum())} if invalid.any() else {}
    codes = np.bincount(np.asarray(grasps.rejected)[invalid], minlength=len(GENERATOR_REJECTIONS))
    return {GENERATOR_REJECTIONS[k]: int(n) for k, n in enumerate(codes) if n and k}


def describe(rejections: dict[str, dict[str, int]]) -> list[str]:
    """One line per stage that rejected candidates: ``"stage: n reason, m reason"``."""
    return [f"{stage}: " + ", ".join(f"{n} {reason}" for reason, n in counts.items())
            for stage, counts in rejections.items() if counts]
