"""Free-floating grasp trials in the cell, with MuJoCo on the CPU (the full-cell ones, with the arm, are
``experiments.cell_trials``).

Free-floating (FACTS.md section 5 protocol):
One trial, from the settled scene: the hand appears at the pre-grasp (``pregrasp_distance`` back along the
approach) opened to the grasp's width; it approaches along +z, closes with the force-limited actuator, lifts
``lift_height`` straight up and shakes. Success: the object still touches both pads and moved less than
``max_slip`` m and ``max_tilt`` rad relative to the hand since the fingers closed (``outcomes.verdict``).
Failure reasons (``outcomes.Outcome``): collision at pre-grasp, hit the printer, nothing grasped, dropped,
slipped.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from ..robot.grippers import load_gripper
from .cell import (
    Cell,
    build_cell,
    in_hand_motion,
    object_in_hand,
    object_poses,
    place_object,
    set_gripper_pose,
    settle,
)
from .gripper import set_finger_opening
from .outcomes import MAX_SLIP, MAX_TILT, Outcome, verdict
from .pool import process_pool


@dataclasses.dataclass(frozen=True)
class TrialConfig:
    """Seconds, metres, radians."""

    pregrasp_distance: float = 0.08
    approach_time: float = 0.5
    close_time: float = 0.5
    lift_height: float = 0.15
    lift_time: float = 0.6
    shake_amplitude: float = 0.03
    shake_cycles: int = 2
    shake_time: float = 0.6
    max_slip: float = MAX_SLIP
    max_tilt: float = MAX_TILT


@dataclasses.dataclass(frozen=True)
class TrialResult:
    success: bool
    reason: Outcome
    slip: float | None = None  # m, object displacement relative to the hand by the end (None: not lifted)
    tilt: float | None = None  # rad


def trial_result(cfg: TrialConfig, held: bool, slip: float, tilt: float) -> TrialResult:
    """The end of a trial that lifted and shook: both pads still on the object (``held``), and how far it
    moved in the hand (``slip`` m, ``tilt`` rad) against the config's limits."""
    reason = verdict(held, slip, tilt, max_slip=cfg.max_slip, max_tilt=cfg.max_tilt)
    return TrialResult(reason == Outcome.HELD, reason, slip, tilt)


def _geoms_of(model, body_ids) -> np.ndarray:
    return np.flatnonzero(np.isin(model.geom_bodyid, body_ids))


class TrialRunner:
    """Runs trials on one settled cell (built with ``free_gripper``); the settled state is restored first."""

    def __init__(self, cell: Cell, object_index: int = 0, config: TrialConfig | None = None):
        self.cell, self.config = cell, config or TrialConfig()
        m = cell.model
        self.object = object_index
        self.initial = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION))
        mujoco.mj_getState(m, cell.data, self.initial, mujoco.mjtState.mjSTATE_INTEGRATION)
        hand = m.body("gripper").id
        fingers = [m.body("gripper_finger_plus").id, m.body("gripper_finger_minus").id]
        self.gripper_geoms = _geoms_of(m, [hand, *fingers])
        self.pad_geoms = [m.geom("gripper_plus_part0").id, m.geom("gripper_minus_part0").id]
        self.object_geoms = _geoms_of(m, [cell.object_bodies[object_index]])
        self.printer_geoms = _geoms_of(m, [0])
        self.mocap = m.body_mocapid[m.body("gripper_target").id]
        self.actuator = m.actuator("gripper_close").id
        self.open_x = -m.actuator_ctrlrange[self.actuator][0]  # the +x finger's travel, fully open = 0

    def _contacts(self, group_a, group_b) -> set[tuple[int, int]]:
        d = self.cell.data
        pairs = set()
        for c in d.contact[: d.ncon]:
            if (c.geom1 in group_a and c.geom2 in group_b) or (c.geom2 in group_a and c.geom1 in group_b):
                pairs.add((c.geom1, c.geom2))
        return pairs

    def _touching(self, group_a, group_b) -> bool:
        return bool(self._contacts(group_a, group_b))

    def _move(self, start: np.ndarray, end: np.ndarray, seconds: float, watch_printer: bool = False) -> bool:
        """Move the mocap target linearly; False when the hand touched the printer (if watched)."""
        m, d = self.cell.model, self.cell.data
        steps = max(1, int(round(seconds / m.opt.timestep)))
        for k in range(1, steps + 1):
            s = k / steps
            s = s * s * (3 - 2 * s)  # smooth start and stop
            d.mocap_pos[self.mocap] = (1 - s) * start + s * end
            mujoco.mj_step(m, d)
            if watch_printer and k % 10 == 0 and self._touching(self.gripper_geoms, self.printer_geoms):
                return False
        return True

    def _restore(self) -> None:
        m, d = self.cell.model, self.cell.data
        mujoco.mj_setState(m, d, self.initial, mujoco.mjtState.mjSTATE_INTEGRATION)
        d.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(m, d)

    def run(self, T_world_grasp: np.ndarray, width: float) -> TrialResult:
        """One trial of the grasp ``T_world_grasp (4, 4)`` (grasp frame, metres) opened to ``width`` m; the
        cell is back in its settled state afterwards."""
        self._restore()
        try:
            return self._trial(np.asarray(T_world_grasp, np.float64), float(width))
        finally:
            self._restore()

    def _trial(self, T: np.ndarray, width: float) -> TrialResult:
        cfg, m, d = self.config, self.cell.model, self.cell.data
        approach = T[:3, 2]
        pre = T.copy()
        pre[:3, 3] -= cfg.pregrasp_distance * approach
        set_gripper_pose(self.cell, pre)
        opening = float(np.clip(width / 2 - self.open_x, -self.open_x, 0.0))
        set_finger_opening(m, d.qpos, opening)
        d.ctrl[self.actuator] = opening
        mujoco.mj_forward(m, d)
        if self._touching(self.gripper_geoms, np.concatenate([self.printer_geoms, self.object_geoms])):
            return TrialResult(False, Outcome.COLLISION_AT_PREGRASP)
        if not self._move(pre[:3, 3], T[:3, 3], cfg.approach_time, watch_printer=True):
            return TrialResult(False, Outcome.HIT_THE_PRINTER)
        d.ctrl[self.actuator] = -self.open_x
        for _ in range(int(round(cfg.close_time / m.opt.timestep))):
            mujoco.mj_step(m, d)
        if not all(self._touching([pad], self.object_geoms) for pad in self.pad_geoms):
            return TrialResult(False, Outcome.NOTHING_GRASPED)
        before = object_in_hand(self.cell, self.object)
        top = T[:3, 3] + [0.0, 0.0, cfg.lift_height]
        self._move(T[:3, 3], top, cfg.lift_time)
        sideways = np.cross(approach, [0.0, 0.0, 1.0])
        sideways = sideways / n if (n := np.linalg.norm(sideways)) > 1e-6 else np.array([0.0, 1.0, 0.0])
        quarter = cfg.shake_time / (4 * cfg.shake_cycles)
        left, right = top + cfg.shake_amplitude * sideways, top - cfg.shake_amplitude * sideways
        for _ in range(cfg.shake_cycles):
            self._move(top, left, quarter)
            self._move(left, right, 2 * quarter)
            self._move(right, top, quarter)
        slip, tilt = in_hand_motion(before, object_in_hand(self.cell, self.object))
        held = all(self._touching([pad], self.object_geoms) for pad in self.pad_geoms)
        return trial_result(cfg, held, slip, tilt)


def topdown_grasp(cell: Cell, gripper, index: int = 0, yaw: float = 0.0, offset: float = 0.0,
                  clearance: float = 0.015, bed_gap: float = 0.008) -> tuple[np.ndarray, float]:
    """A hand-placed grasp straight down on object ``index``: closing axis horizontal at ``yaw`` rad through
    the centre of the object's bounding box, shifted ``offset`` m across it (``offset`` beyond the object
    gives a grasp that misses); opened to the object's extent along the closing axis + 2 ``clearance``; the
    pads' centre (where they are at that opening) 3 cm below the top, fingertips at least ``bed_gap`` above
    the bed. Returns ``(T_world_grasp (4, 4), width)``."""
    T_obj = object_poses(cell)[index]
    V = cell.sim_objects[index].mesh.vertices @ T_obj[:3, :3].T + T_obj[:3, 3]
    x = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    y = np.cross(z, x)
    width = float(min(np.ptp(V @ x) + 2 * clearance, gripper.max_width))
    pad_depth = float(np.asarray(gripper.finger_offset(np.array([width])))[0, 2])  # base -> pad centre, m
    tip = max(p.extents[2] for p in gripper.finger_parts) / 2
    centre = 0.5 * (V.min(axis=0) + V.max(axis=0))
    pad_z = max(V[:, 2].max() - 0.03, cell.printer.bed_top + bed_gap + tip)
    tcp = np.array([*(centre[:2] + offset * y[:2]), pad_z])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = tcp - pad_depth * z
    return T, width


_RUNNER: TrialRunner | None = None  # one per TrialPool worker process


def _worker_init(name: str, seed: int, xy, yaw: float) -> None:
    global _RUNNER
    cell = build_cell([name], seed=seed, free_gripper=load_gripper())
    if xy is not None:
        place_object(cell, 0, xy, yaw)
    settle(cell)
    _RUNNER = TrialRunner(cell)


def _worker_run(job):
    poses, widths = job
    return [_RUNNER.run(T, w) for T, w in zip(poses, widths, strict=True)]


class TrialPool:
    """``workers`` processes, each with its own settled copy of a one-object cell (built from ``seed``;
    ``xy``/``yaw`` place the object there instead of at random). ``run(poses (G, 4, 4), widths (G,))``
    returns G ``TrialResult`` in order. Use as a context manager."""

    def __init__(self, name: str, seed: int = 0, workers: int = 1, xy=None, yaw: float = 0.0):
        self.workers = workers
        self.pool = process_pool(workers, _worker_init, (name, seed, xy, yaw))
        list(self.pool.map(_worker_run, [(np.zeros((0, 4, 4)), np.zeros(0))] * workers))  # start and settle

    def run(self, poses, widths) -> list:
        poses, widths = np.asarray(poses, np.float64), np.asarray(widths, np.float64)
        chunks = list(zip(np.array_split(poses, self.workers), np.array_split(widths, self.workers), strict=True))
        return [r for part in self.pool.map(_worker_run, chunks) for r in part]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.pool.shutdown()
