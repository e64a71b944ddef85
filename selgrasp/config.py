"""Settings of every stage as frozen dataclasses, one per stage, and ``PipelineConfig`` holding them all.

``PipelineConfig.from_yaml(path)`` / ``to_yaml(path)`` read and write them; unknown keys are errors. Units:
metres, radians, seconds. A run is reproducible from its config (the seed is part of it).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path


@dataclasses.dataclass(frozen=True)
class PerceptionConfig:
    """Stages 4-8. min/max_depth: valid depth range, m (the D435 sees from about 0.16 m); max_object_points:
    random subset of the masked points kept for stages 6 and 9; nb_neighbors, std_ratio: Open3D's statistical
    outlier removal; voxel_size: scene downsampling, m; self_filter_margin: scene points closer than this to
    the (open) wrist-mounted gripper are the gripper itself and are dropped, m."""

    min_depth: float = 0.15
    max_depth: float = 1.5
    max_object_points: int = 2048
    nb_neighbors: int = 20
    std_ratio: float = 2.0
    voxel_size: float = 0.005
    self_filter_margin: float = 0.005


@dataclasses.dataclass(frozen=True)
class SupportConfig:
    """Stage 8, the support plane under the target when ``collision.plane`` is not given
    (``selgrasp.pipeline.support``). estimate: fit it to the scene cloud (False: no plane unless given);
    radius: the scene points within this of the target's centre take part, m; tolerance: a point this close to
    a plane is on it, m; iterations: RANSAC hypotheses; min_share, min_inliers: the plane must hold at least
    this share of those points and this many; max_gap: the target's lowest points lie at most this far above
    the plane (it rests on it), m; clearance: the hand stays this far above an estimated plane (the fit scatters
    a few millimetres), m."""

    estimate: bool = True
    radius: float = 0.35
    tolerance: float = 0.008
    iterations: int = 300
    min_share: float = 0.15
    min_inliers: int = 300
    max_gap: float = 0.05
    clearance: float = 0.003


@dataclasses.dataclass(frozen=True)
class AntipodalConfig:
    """Stage 9, the weight-free sampler (``selgrasp.models.antipodal``). num_candidates: G; friction: mu of
    the pads on the object (rubber on PLA, 0.7-1.0; Dex-Net's conservative 0.5 finds few level pairs on the
    paper's objects); width_clearance: opening beyond the contacts' distance, m; min_width: smallest contact
    distance, m; normal_neighbours: k of the PCA normals; max_approach_spread: rad; max_axis_tilt: rad, how
    far from level the closing axis may be when the support's normal is known; min_approach_descent: rad, how
    far below level every approach points then at least; depth_range: (low, high) m,
    the pads' centre goes this far past the contacts along the approach (negative: shallower, the contacts
    nearer the fingertips; the 2F-140's pads are 0.07 m long); above_share: with the support's normal
    known, this share of the candidates comes from above (closing level in any direction, the approach down
    the normal tilted by up to max_above_tilt, rad, the fingertips fingertip_clearance m over the object's
    lowest point or higher, up to its top); centring: how much a grasp off the object's centroid loses of its
    priority, the order the survivors are tried in (``selgrasp.models.antipodal``: its weight's lever about the
    pads; the score stage 10 thresholds is not changed, so an off-centre grasp such as a bowl's rim stays)."""

    num_candidates: int = 2000
    friction: float = 0.8
    width_clearance: float = 0.02
    min_width: float = 0.004
    normal_neighbours: int = 20
    max_approach_spread: float = math.pi / 3
    max_axis_tilt: float = math.radians(25.0)
    min_approach_descent: float = math.radians(15.0)
    depth_range: tuple[float, float] = (-0.03, 0.01)
    above_share: float = 0.5
    max_above_tilt: float = math.radians(30.0)
    fingertip_clearance: float = 0.01
    centring: float = 0.3


@dataclasses.dataclass(frozen=True)
class GraspNetConfig:
    """Stage 9, the learned generator (``selgrasp.models.graspnet``). num_candidates: K latent samples;
    refine_steps: gradient steps on each pose and opening raising the evaluator's log-probability of success
    less ``collision_weight`` x the engine's penetration cost (m^2) against the scene and, when the pipeline has
    one, the squared depth of the gripper's lowest point under ``collision_margin`` above the support plane
    (0: the paper's variant, no refinement); step_size: gradient step; max_translation (m), max_rotation (rad)
    and max_opening (m, of the width): the cap on each step; collision_margin: clearance the costs ask for,
    m; refine_points: the refinement sees this many scene points, those nearest the object (stage 11 still
    checks all), and each grasp the ``near_points`` of them nearest its gripper before the first step;
    seat_depth: None, m or "learned": each decoded grasp is first moved along its approach until the pads'
    centre lies this far past the object's nearest point between the fingers ("learned": as far as the
    weights' seat head predicts for that grasp), and opened to the object's extent there plus
    ``seat_clearance`` m (the object deep between the pads; before any refinement);
    weights: a weights file, or "printer" (the bundled weights fine-tuned on the printer alone: the simulated
    printer cell's; default: the bundled default weights, trained on tables, totes and the printer)."""

    num_candidates: int = 1000
    refine_steps: int = 10
    step_size: float = 0.02
    max_translation: float = 0.008
    max_rotation: float = math.radians(5.0)
    max_opening: float = 0.01
    collision_weight: float = 1.0e4
    collision_margin: float = 0.008
    refine_points: int = 512
    near_points: int = 64
    seat_depth: float | str | None = None
    seat_clearance: float = 0.02
    weights: str | None = None


@dataclasses.dataclass(frozen=True)
class FilterConfig:
    """Stage 10. Keep score > min_score and orientation within the limits of the current gripper orientation:
    the angle between approach axes and the geodesic angle of the rotation (180-degree twin counted), rad;
    pi switches a limit off; with a support plane, no approach may rise more than max_approach_rise (rad)
    above level: that hand would come up from under the support."""

    min_score: float = 0.8
    max_approach_angle: float = math.radians(60.0)
    max_rotation_angle: float = math.pi
    max_approach_rise: float = math.radians(10.0)


@dataclasses.dataclass(frozen=True)
class CollisionConfig:
    """Stage 11. margin: clearance, m; backend: "auto" | "jax" | "warp" | "numpy"; plane: optional (a, b, c, d)
    with free space a x + b y + c z + d > 0 (|(a, b, c)| = 1, metres) in ``plane_frame`` ("camera" or "base"),
    checked with the hand open along the approach and, at the grasp, closed until the target's points stop the pads
    (``GripperModel.closed_widths``; fully where none lies between them); approach_checks: how many more hand
    poses, evenly spaced back along the approach up to the pre-grasp (``robot.pregrasp_distance``), must be free
    too (0: the grasp pose only, as in the paper); path_margin:
    clearance of the open hand on its way to the pre-grasp (stage 13), m (waypoints are 3 cm apart and a
    servoed arm lags its trajectory); arm_margin: clearance of the arm's links (capsules, ``robot.arm_clearance``)
    from the scene cloud and known obstacles at the grasp's poses and all along the path, m."""

    margin: float = 0.0
    backend: str = "auto"
    plane: tuple[float, float, float, float] | None = None
    plane_frame: str = "camera"
    approach_checks: int = 4
    path_margin: float = 0.015
    arm_margin: float = 0.005


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    """Stages 12-13. T_flange_gripper, T_gripper_camera: hand-eye mount, 4x4 nested lists (None: the 2F-140 /
    D435 defaults of ``selgrasp.robot.mount``); home: joints (rad) the current pose's IK is chosen near when
    only a camera pose is given; velocity/acceleration limits per joint, rad/s and rad/s^2; pregrasp_distance:
    back-off along the approach, m; lift_height: straight up in the base frame, m; entry_distance: when > 0,
    the hand first turns to the grasp's orientation this far out from the pre-grasp, level (base frame) and
    away from the approach, then moves in (how a hand enters a machine through its front), m;
    min_link_height: when set, the arm's joints from the shoulder on stay this high above the base's z = 0
    plane all along the path (a table-mounted arm and its table; mind the links' radii), m; rate_hz:
    sampling."""

    T_flange_gripper: tuple | None = None
    T_gripper_camera: tuple | None = None
    home: tuple[float, ...] = (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)
    max_velocity: float = math.pi
    max_acceleration: float = math.pi
    pregrasp_distance: float = 0.08
    lift_height: float = 0.15
    entry_distance: float = 0.0
    min_link_height: float | None = None
    rate_hz: float = 125.0


NAMED_GENERATORS = ("antipodal", "graspnet")
COMBINED_GENERATORS = ("graspnet+antipodal", "antipodal+graspnet")  # both propose, the first's tried first
GRASP_GENERATORS = ("auto", *NAMED_GENERATORS, *COMBINED_GENERATORS)  # auto: see PipelineConfig


@dataclasses.dataclass(frozen=True)
class PipelineConfig:
    """grasp_generator: stage 9's generator, "antipodal" (settings in ``generator``), "graspnet" (the
    learned one, settings in ``graspnet``; it needs the support's up-normal: a ``collision.plane``, a robot
    pose or an estimated support plane), a pair "A+B" (both: B's grasps are proposed and tried only where A's
    give no plan, ``models.combined``) or "auto": "graspnet+antipodal" where the normal is given (a
    ``collision.plane`` or a robot pose: the printer cell, where the learned generator was measured better),
    "antipodal+graspnet" where only an estimated support plane gives it (real tables: the sampler alone picks
    67 of the 70 objects of the real development frames, the pair 68), else "antipodal" (benchmarks/pages/generator.md,
    issue 39)."""

    gripper: str = "robotiq_2f140"
    seed: int = 0
    perception: PerceptionConfig = PerceptionConfig()
    support: SupportConfig = SupportConfig()
    grasp_generator: str = "auto"
    generator: AntipodalConfig = AntipodalConfig()
    graspnet: GraspNetConfig = GraspNetConfig()
    filters: FilterConfig = FilterConfig()
    collision: CollisionConfig = CollisionConfig()
    robot: RobotConfig = RobotConfig()

    def __post_init__(self):
        from .config_rules import problems

        if self.grasp_generator not in GRASP_GENERATORS:
            raise ValueError(f"config.grasp_generator: expected one of {list(GRASP_GENERATORS)}, "
                             f"got {self.grasp_generator!r}")
        if found := problems(self):
            raise ValueError("; ".join(found))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict, base: PipelineConfig | None = None) -> PipelineConfig:
        """The config ``data`` (nested mappings of field names) gives; fields it leaves out keep ``base``'s
        values (default ``PipelineConfig()``)."""
        return _build(cls, data, "config", base)

    def to_yaml(self, path: str | Path) -> None:
        import yaml

        Path(path).write_text(yaml.safe_dump(_plain(self.to_dict()), sort_keys=False))

    @classmethod
    def from_yaml(cls, path: str | Path, base: PipelineConfig | None = None) -> PipelineConfig:
        """``from_dict`` of the mapping in the YAML file ``path``."""
        return cls.from_dict(yaml_mapping(path), base)


def check_margins(config: PipelineConfig, band: float) -> None:
    """The clearances the collision checks take, at most the gripper's grids' ``band`` (m): refused now, not
    at stage 11."""
    c = config.collision
    for key, value in (("collision.margin", c.margin), ("collision.path_margin", c.path_margin),
                       ("graspnet.collision_margin", config.graspnet.collision_margin)):
        if value > band:
            raise ValueError(f"config.{key}: expected at most the gripper's band = {band:g} m, got {value}")


def yaml_mapping(path: str | Path) -> dict:
    """The mapping a config YAML file holds (empty file: {})."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config: file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ValueError(f"config: {path} is not valid YAML ({getattr(err, 'problem', None) or err}{where})") from None
    if not isinstance(data, dict):
        raise ValueError(f"config: {path} must hold a mapping, got {type(data).__name__}")
    return data


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, list | tuple) else value


def _build(cls, data: dict, where: str, base=None):
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f"{where}: unknown keys {unknown}; expected some of {sorted(fields)}")
    base = cls() if base is None else base
    values = {}
    for name, value in data.items():
        default = getattr(base, name)
        if dataclasses.is_dataclass(default):
            values[name] = _build(type(default), value, f"{where}.{name}", default)
        else:
            values[name] = _tuples(value)
    return dataclasses.replace(base, **values)
