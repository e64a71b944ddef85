"""Two stage-9 generators as one: both propose, every candidate goes through stages 10-13, and the first one's
verified grasps are tried before the second's (``PipelineConfig.grasp_generator`` "graspnet+antipodal" or
"antipodal+graspnet"). The pipeline runs a ``lazy`` one as the first alone, and both only where the first's
grasps give no plan: the same choice, at the first's cost where it has one."""

from __future__ import annotations

import jax
import numpy as np

from ..types import GENERATOR_REJECTIONS, Grasps
from .protocol import scene_arguments


class CombinedGenerator:
    """``CombinedGenerator(first, second)(key, points (N, 3), valid (N,), normals=None, support_normal=None,
    scene_points=None, support_plane=None) -> Grasps`` of G1 + G2 candidates (camera frame, m): the first's,
    then the second's, each with its own scores (stage 10 thresholds each generator's score).

    ``tier`` puts every grasp of the first before every grasp of the second, each keeping its own order (its
    ``ranking_key`` as ``priority``), so the pipeline tries the second's only where none of the first's
    survives. ``scene_points`` and ``support_plane`` go to the generators that want the scene
    (``wants_scene``). The first gets ``key`` (its grasps are those it gives alone), the second
    ``jax.random.fold_in(key, 1)``. ``lazy``: ``selgrasp.pipeline.run`` plans with the first alone and calls
    this (both) only where that plan chose no grasp. Either may be a ``Deferred`` one.
    """

    def __init__(self, first, second, lazy: bool = True):
        self.first, self.second, self.lazy = first, second, lazy

    def both(self, first_grasps: Grasps | None = None) -> CombinedGenerator:
        """This pair, not lazy: one call proposes both generators' grasps (``first_grasps``: what the first
        already gave for the same key and cloud, used instead of calling it again)."""
        first = self.first if first_grasps is None else lambda *args, **kwargs: first_grasps
        return CombinedGenerator(first, self.second, lazy=False)

    @property
    def wants_scene(self) -> bool:
        return any(getattr(g, "wants_scene", False) for g in (self.first, self.second))

    def __call__(self, key, points, valid, normals=None, support_normal=None, scene_points=None,
                 support_plane=None) -> Grasps:
        parts = []
        for generator, k in ((self.first, key), (self.second, jax.random.fold_in(key, 1))):
            scene = scene_arguments(generator, scene_points, support_plane)
            parts.append(Grasps(*(None if a is None else np.asarray(a)
                                  for a in generator(k, points, valid, normals, support_normal, **scene))))
        first, second = parts
        rejected = None
        if first.rejected is not None or second.rejected is not None:
            rejected = np.concatenate([_reasons(g) for g in parts])
        return Grasps(np.concatenate([first.poses, second.poses]), np.concatenate([first.widths, second.widths]),
                      np.concatenate([first.scores, second.scores]), np.concatenate([first.valid, second.valid]),
                      rejected, np.concatenate([g.ranking_key() for g in parts]),
                      np.repeat(np.arange(2, dtype=np.int8), [len(first.valid), len(second.valid)]))


class Deferred:
    """A generator built by ``build()`` on first use (its ``wants_scene`` or a call): a pair's second, which
    most plans never call, costs nothing there (the learned generator's weights take ~1.3 s to load)."""

    def __init__(self, build):
        self._build, self._generator = build, None

    @property
    def generator(self):
        if self._generator is None:
            self._generator = self._build()
        return self._generator

    @property
    def wants_scene(self) -> bool:
        return getattr(self.generator, "wants_scene", False)

    def __call__(self, *args, **kwargs) -> Grasps:
        return self.generator(*args, **kwargs)


def _reasons(grasps: Grasps) -> np.ndarray:
    """``(G,)`` int8 rejection codes; a generator that gives none: "not generated" on its invalid slots."""
    if grasps.rejected is not None:
        return np.asarray(grasps.rejected, np.int8)
    code = GENERATOR_REJECTIONS.index("not generated")
    return np.where(np.asarray(grasps.valid, bool), 0, code).astype(np.int8)
