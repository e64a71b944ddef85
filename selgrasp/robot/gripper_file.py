"""A user's gripper from a small YAML or JSON file (``selgrasp plan --gripper hand.yaml``).

One mesh at a fixed opening::

    name: my_hand
    mesh: hand.stl            # paths relative to this file
    max_width: 0.08           # m (in ``units``)
    tcp_depth: 0.10           # grasp centre along the approach, m (default: the mesh's middle)

or a body and one finger that moves::

    name: my_hand
    units: mm                 # m (default) or mm: meshes and lengths of this file
    closing_axis: y           # the meshes' closing axis, x (default) or y (a Franka hand's meshes close along y)
    body: body.stl            # grasp frame: origin at the mount face, +z the approach
    finger: finger.stl        # the +x finger in its own frame: inner (pad) face on x = 0, the rest at x >= 0
    max_width: 80
    tcp_depth: 103.4
    finger_z: 85.4            # its frame's height along the approach: one number, or [[width, z], ...]
                              # for fingers that rise as they close (linkages), interpolated

Meshes are checked for their size: a gripper that spans more than ``MAX_SPAN`` m is in the wrong units.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh

from .gripper import GripperModel

UNITS = {"m": 1.0, "mm": 0.001}
KEYS = {"name", "units", "closing_axis", "mesh", "body", "finger", "max_width", "tcp_depth", "finger_z"}
TO_X = {"x": np.eye(4), "y": trimesh.transformations.rotation_matrix(-np.pi / 2, [0, 0, 1])}  # y -> x


def load_gripper_file(path) -> GripperModel:
    """The ``GripperModel`` a gripper file describes (see the module docstring); errors name the key."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"gripper: file not found: {path}")
    text = path.read_text()
    if path.suffix.lower() == ".json":
        spec = json.loads(text)
    else:
        import yaml

        spec = yaml.safe_load(text)
    where = f"gripper file {path}"
    if not isinstance(spec, dict):
        raise ValueError(f"{where}: expected a mapping of {sorted(KEYS)}, got {type(spec).__name__}")
    unknown = sorted(set(spec) - KEYS)
    if unknown:
        raise ValueError(f"{where}: unknown keys {unknown}; expected some of {sorted(KEYS)}")
    units = spec.get("units", "m")
    if units not in UNITS:
        raise ValueError(f"{where}: units: expected one of {sorted(UNITS)}, got {units!r}")
    axis = spec.get("closing_axis", "x")
    if axis not in TO_X:
        raise ValueError(f"{where}: closing_axis: expected 'x' or 'y', got {axis!r}")
    scale = UNITS[units]

    def length(key: str, required: bool = True):
        if key not in spec:
            if required:
                raise ValueError(f"{where}: {key} is missing (a length in {units})")
            return None
        value = spec[key]
        if not isinstance(value, int | float) or not value > 0:
            raise ValueError(f"{where}: {key}: expected a positive length in {units}, got {value!r}")
        return float(value) * scale

    def mesh(key: str) -> trimesh.Trimesh:
        file = path.parent / str(spec[key])
        if not file.is_file():
            raise FileNotFoundError(f"{where}: {key}: mesh file not found: {file}")
        loaded = trimesh.load(file, force="mesh")
        loaded.apply_scale(scale)
        loaded.apply_transform(TO_X[axis])
        return loaded

    name = str(spec.get("name", path.stem))
    max_width, tcp_depth = length("max_width"), length("tcp_depth", required="mesh" not in spec)
    if ("mesh" in spec) == ("body" in spec or "finger" in spec):
        raise ValueError(f"{where}: give either mesh (a fixed opening) or body and finger (moving fingers)")
    if "mesh" in spec:
        return GripperModel.from_mesh(mesh("mesh"), max_width, tcp_depth, name=name)
    if "body" not in spec or "finger" not in spec:
        raise ValueError(f"{where}: moving fingers need both body and finger meshes")
    return GripperModel.from_parts(mesh("body"), mesh("finger"), _finger_offset(spec.get("finger_z"), scale, where),
                                   max_width, tcp_depth, name=name)


def _finger_offset(finger_z, scale: float, where: str):
    """``widths (K,) -> (K, 3)``: the +x finger's frame at (w / 2, 0, z(w))."""
    if isinstance(finger_z, int | float):
        table = np.array([[0.0, float(finger_z)], [1.0, float(finger_z)]]) * scale
    else:
        table = np.asarray(finger_z if finger_z is not None else [], dtype=np.float64) * scale
        if table.ndim != 2 or table.shape[1] != 2 or len(table) < 2 or np.any(np.diff(table[:, 0]) <= 0):
            raise ValueError(f"{where}: finger_z: expected one number or [[width, z], ...] with increasing widths, "
                             f"got {finger_z!r}")

    def offset(widths):
        w = np.asarray(widths, dtype=np.float64)
        return np.stack([w / 2, np.zeros_like(w), np.interp(w, table[:, 0], table[:, 1])], axis=-1)

    return offset
