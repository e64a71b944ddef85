"""What each ``PipelineConfig`` setting may hold: its type (from the dataclass annotations) and its range.

``problems(config)`` lists one message per bad setting, naming the key, the value and what is allowed;
``PipelineConfig`` raises them together when it is made, so a bad value is refused before any work.
Numbers are >= 0 unless a rule below says otherwise (every length, angle, count and weight here is).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import types
import typing

ANY = (-math.inf, math.inf)
POSITIVE = (0.0, math.inf, "> 0")
FRACTION = (0.0, 1.0)
ANGLE = (0.0, 2 * math.pi)  # rad; pi and more switch a limit off
AT_LEAST_ONE = (1, math.inf)

RANGES = {  # "section.field" -> (low, high[, "> 0": low excluded]); numbers not listed: >= 0
    "perception.min_depth": POSITIVE, "perception.max_depth": POSITIVE, "perception.voxel_size": POSITIVE,
    "perception.max_object_points": AT_LEAST_ONE, "perception.nb_neighbors": AT_LEAST_ONE,
    "perception.std_ratio": POSITIVE,
    "support.radius": POSITIVE, "support.tolerance": POSITIVE, "support.iterations": AT_LEAST_ONE,
    "support.min_share": FRACTION,
    "generator.num_candidates": AT_LEAST_ONE, "generator.friction": POSITIVE,
    "generator.normal_neighbours": (3, math.inf),
    "generator.max_approach_spread": ANGLE, "generator.max_axis_tilt": ANGLE, "generator.min_approach_descent": ANGLE,
    "generator.depth_range": ANY, "generator.above_share": FRACTION, "generator.max_above_tilt": ANGLE,
    "generator.fingertip_clearance": ANY,
    "graspnet.num_candidates": AT_LEAST_ONE, "graspnet.max_rotation": ANGLE, "graspnet.refine_points": AT_LEAST_ONE,
    "graspnet.near_points": AT_LEAST_ONE,
    "filters.min_score": FRACTION, "filters.max_approach_angle": ANGLE, "filters.max_rotation_angle": ANGLE,
    "filters.max_approach_rise": ANGLE,
    "collision.plane": ANY,
    "robot.T_flange_gripper": ANY, "robot.T_gripper_camera": ANY, "robot.home": ANY,
    "robot.max_velocity": POSITIVE, "robot.max_acceleration": POSITIVE, "robot.rate_hz": POSITIVE,
    "robot.min_link_height": ANY,
}
CHOICES = {"collision.backend": ("auto", "jax", "warp", "numpy"), "collision.plane_frame": ("camera", "base")}
WORDS = {"graspnet.seat_depth": ("learned",)}  # a number's setting that may also hold one of these words
LENGTHS = {"generator.depth_range": 2, "collision.plane": 4, "robot.home": 6}
MATRICES = ("robot.T_flange_gripper", "robot.T_gripper_camera")  # 4 x 4 nested lists


def problems(config) -> list[str]:
    """One message per setting of ``config`` (a ``PipelineConfig``) that breaks its type or range."""
    found = []
    for key, value, hint in _settings(config):
        found += [f"config.{key}: {message}" for message in _field_problems(key, value, hint)]
    if not found:  # rules between settings, on values known to be numbers
        p, (low, high) = config.perception, config.generator.depth_range
        if p.max_depth <= p.min_depth:
            found.append(f"config.perception.max_depth: expected more than min_depth = {p.min_depth}, "
                         f"got {p.max_depth}")
        if low > high:
            found.append(f"config.generator.depth_range: expected (low, high) with low <= high, got {(low, high)}")
    return found


def _settings(config, prefix: str = ""):
    """``(key, value, type hint)`` of every leaf setting, sections flattened to "section.field"."""
    hints = _hints(type(config))
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if dataclasses.is_dataclass(value):
            yield from _settings(value, f"{prefix}{field.name}.")
        else:
            yield f"{prefix}{field.name}", value, hints[field.name]


@functools.cache
def _hints(cls) -> dict:
    return typing.get_type_hints(cls)


def _field_problems(key: str, value, hint) -> list[str]:
    allowed = _none_allowed(hint)
    if value is None:
        return [] if allowed else [f"expected {_describe(hint)}, got None"]
    kind = _base(hint)
    if key in CHOICES:
        return [] if value in CHOICES[key] else [f"expected one of {list(CHOICES[key])}, got {value!r}"]
    if key in WORDS and isinstance(value, str):
        return [] if value in WORDS[key] else [f"expected a number or one of {list(WORDS[key])}, got {value!r}"]
    if kind in (int, float):
        return _number_problems(key, value, kind)
    if kind is bool:
        return [] if isinstance(value, bool) else [f"expected true or false, got {value!r}"]
    if kind is str:
        return [] if isinstance(value, str) else [f"expected a string, got {value!r}"]
    if kind is tuple:
        return _sequence_problems(key, value)
    return []


def _number_problems(key: str, value, kind) -> list[str]:
    integer = kind is int
    if isinstance(value, bool) or not isinstance(value, numbers.Integral if integer else numbers.Real):
        return [f"expected {'an integer' if integer else 'a number'}, got {value!r} ({type(value).__name__})"]
    if not math.isfinite(value):
        return [f"expected a finite number, got {value!r}"]
    low, high, *strict = RANGES.get(key, (0, math.inf))
    if value < low or value > high or (strict and value <= low):
        bound = strict[0] if strict else f">= {low}" if high == math.inf else f"in [{low}, {high:.4g}]"
        return [f"expected a value {bound}, got {value!r}"]
    return []


def _sequence_problems(key: str, value) -> list[str]:
    if key in MATRICES:
        rows = value if isinstance(value, (list, tuple)) else ()
        if len(rows) != 4 or any(not isinstance(r, (list, tuple)) or len(r) != 4 or not all(_real(x) for x in r)
                                 for r in rows):
            return [f"expected a 4 x 4 matrix (nested lists of numbers), got {value!r}"]
        return []
    n = LENGTHS.get(key)
    if not isinstance(value, (list, tuple)) or (n and len(value) != n) or not all(_real(x) for x in value):
        return [f"expected {n or 'a list of'} numbers, got {value!r}"]
    return []


def _real(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(x)


def _none_allowed(hint) -> bool:
    return type(None) in typing.get_args(hint) if _is_union(hint) else False


def _base(hint):
    if _is_union(hint):
        hint = next(a for a in typing.get_args(hint) if a is not type(None))
    return typing.get_origin(hint) or hint


def _is_union(hint) -> bool:
    return isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union


def _describe(hint) -> str:
    return getattr(_base(hint), "__name__", str(hint))
