"""Weights on disk: ``NAME.eqx`` (the model's arrays, float16) beside ``NAME.json`` (its ``ModelConfig`` and
the model card). Two ship in ``selgrasp/assets/models`` (``BUNDLED``): ``graspnet.eqx``, the default (tables,
totes and the printer; with a seat head, for ``graspnet.seat_depth: learned``), and ``graspnet-printer.eqx``
("printer": fine-tuned on the printer alone, what the simulated printer cell runs)."""

from __future__ import annotations

import dataclasses
import functools
import json
from importlib import resources
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .model import GraspNet, ModelConfig

BUNDLED = {"default": "graspnet.eqx", "printer": "graspnet-printer.eqx"}


def bundled_weights(name: str = "default") -> Path:
    """The bundled weights file of ``name`` (a key of ``BUNDLED``)."""
    if name not in BUNDLED:
        raise ValueError(f"weights: expected a file or one of {list(BUNDLED)}, got {name!r}")
    return Path(str(resources.files("selgrasp") / "assets" / "models" / BUNDLED[name]))


def _cast(model, dtype):
    return jax.tree_util.tree_map(lambda a: a.astype(dtype) if eqx.is_inexact_array(a) else a, model)


def save_weights(model: GraspNet, path, card: dict) -> Path:
    """Write ``path`` (``.eqx``, float16) and its ``.json`` (``{"config": ModelConfig, "card": card}``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    eqx.tree_serialise_leaves(path, _cast(model, jnp.float16))
    path.with_suffix(".json").write_text(json.dumps(
        {"config": dataclasses.asdict(model.config), "card": card}, indent=1))
    return path


def load_weights(path=None) -> GraspNet:
    """The model saved at ``path`` (a file, or a name of ``BUNDLED``; default: the bundled default weights), as
    float32. Loaded once per file version (path and modification times): the model is immutable, so every
    caller shares it (the pipeline asks for it on each run). The first load in a process takes ~1.3 s on a
    2-core CPU (built from its shapes: initialising it for real first took 10 s of small compiles)."""
    path = bundled_weights(path or "default") if path is None or path in BUNDLED else path
    path = Path(path)
    meta_path = path.with_suffix(".json")
    if not path.is_file() or not meta_path.is_file():
        raise FileNotFoundError(f"weights: {path} and {meta_path.name} are needed; train them with "
                                "`selgrasp train-generator` (or use the antipodal generator)")
    return _load(path.resolve(), path.stat().st_mtime_ns, meta_path.stat().st_mtime_ns)


@functools.lru_cache(maxsize=4)
def _load(path: Path, _weights_mtime: int, _meta_mtime: int) -> GraspNet:
    meta = json.loads(path.with_suffix(".json").read_text())
    config = ModelConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in meta["config"].items()})
    shapes = eqx.filter_eval_shape(GraspNet, config, jax.random.key(0))  # no arrays made, nothing compiled
    like = jax.tree_util.tree_map(
        lambda a: jax.ShapeDtypeStruct(a.shape, jnp.float16) if jnp.issubdtype(a.dtype, jnp.floating) else a,
        shapes, is_leaf=lambda a: isinstance(a, jax.ShapeDtypeStruct))
    loaded = eqx.tree_deserialise_leaves(path, like)
    return jax.tree_util.tree_map(  # cast by NumPy: one XLA convert per leaf shape would compile each
        lambda a: jnp.asarray(np.asarray(a, np.float32)) if eqx.is_inexact_array(a) else a, loaded)
