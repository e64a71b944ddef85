"""Free-floating grasp trials batched with MJX (MuJoCo in JAX): thousands at once on a GPU.

The protocol, the phases and the success test are ``trials.TrialRunner``'s, step for step (the same mocap
schedule, the same contact checks every 10 steps while approaching), so the two agree trial by trial up to the
engines' numerical differences (MJX solves contacts with its own code; a trial on the edge of slipping can
go either way). One call runs a batch: every trial starts from the cell's settled state.

MJX compiles every possible contact pair of the model into the step, so trials run on a lean cell
(``build_cell(lean=True)``: no printer frame, a few merged convex parts per object, box geoms for the hand).
Use the same cell for CPU trials when comparing the two. MJX solves the cell with pyramidal friction cones
(MJX's elliptic cones made a step 90x slower, measured on a CPU), the CPU trials with the cell's elliptic ones.

    cell = build_cell(["gearbox"], free_gripper=load_gripper(), lean=True)
    settle(cell)
    results = MjxTrials(cell).run(poses, widths)     # list of TrialResult, like TrialRunner.run
"""

from __future__ import annotations

import copy

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from ..transforms import quaternion_wxyz
from .cell import Cell
from .gripper import finger_joints
from .outcomes import Outcome
from .trials import TrialConfig, TrialResult, _geoms_of, trial_result

CHECK_EVERY = 10  # steps between contact checks while approaching, as TrialRunner


def _smooth(s):
    return s * s * (3 - 2 * s)


class MjxTrials:
    """Batched free-floating trials on one settled cell (built with ``free_gripper``, see the module docstring).
    ``run(poses (B, 4, 4), widths (B,))`` -> B ``TrialResult``; ``batch`` trials go to the device at once.
    ``iterations`` / ``ls_iterations``: caps on the constraint solver's iterations and line-search steps (default:
    the cell's, 100 and 50; batched, every step costs as much as its slowest trial)."""

    def __init__(self, cell: Cell, object_index: int = 0, config: TrialConfig | None = None, batch: int = 1024,
                 iterations: int | None = None, ls_iterations: int | None = None):
        self.config, self.batch = config or TrialConfig(), batch
        caps = {k: v for k, v in dict(iterations=iterations, ls_iterations=ls_iterations).items() if v is not None}
        if any(v < 1 for v in caps.values()):
            raise ValueError(f"iterations, ls_iterations: expected >= 1, got {caps}")
        m = copy.deepcopy(cell.model)
        m.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
        for name, value in caps.items():
            setattr(m.opt, name, value)
        settled = mujoco.MjData(m)  # the cell's state, its constraints laid out for the pyramidal cones
        for field in ("qpos", "qvel", "act", "ctrl", "mocap_pos", "mocap_quat"):
            getattr(settled, field)[:] = getattr(cell.data, field)
        mujoco.mj_forward(m, settled)
        self.dt = float(m.opt.timestep)
        self.model = mjx.put_model(m)
        self.settled = mjx.put_data(m, settled).replace(qacc_warmstart=jnp.zeros(m.nv))
        hand = m.body("gripper").id
        self.hand_body, self.object_body = hand, int(cell.object_bodies[object_index])
        self.free_qpos = int(m.jnt_qposadr[m.body_jntadr[hand]])
        self.free_dof = int(m.jnt_dofadr[m.body_jntadr[hand]])
        self.finger_x, self.finger_z, coupling = finger_joints(m)
        self.coupling = jnp.asarray(coupling[::-1], jnp.float32)  # highest power first, for jnp.polyval
        self.mocap = int(m.body_mocapid[m.body("gripper_target").id])
        self.actuator = m.actuator("gripper_close").id
        self.open_x = float(-m.actuator_ctrlrange[self.actuator][0])
        fingers = [m.body("gripper_finger_plus").id, m.body("gripper_finger_minus").id]
        gripper = _geoms_of(m, [hand, *fingers])
        objects = _geoms_of(m, [self.object_body])
        printer = _geoms_of(m, [0])
        pads = [m.geom("gripper_plus_part0").id, m.geom("gripper_minus_part0").id]
        groups = dict(pre=(gripper, np.concatenate([printer, objects])), printer=(gripper, printer),
                      pad_plus=([pads[0]], objects), pad_minus=([pads[1]], objects))
        self.groups = {k: tuple(np.asarray(g, np.int32) for g in v) for k, v in groups.items()}
        self.schedule = self._schedule()
        self.close_end = int(np.flatnonzero(np.asarray(self.schedule[0]) == 1)[-1])  # last step of the close
        self._run = None  # compiled on first use, or by compile()

    def _touching(self, data, group: str):
        """Whether any geom of the group's first list penetrates one of its second (MJX keeps one contact slot
        per candidate geom pair, with its distance)."""
        a, b = self.groups[group]
        g1, g2 = data._impl.contact.geom[:, 0], data._impl.contact.geom[:, 1]
        pairs = (jnp.isin(g1, a) & jnp.isin(g2, b)) | (jnp.isin(g1, b) & jnp.isin(g2, a))
        return jnp.any((data._impl.contact.dist < 0) & pairs)

    def _holding(self, data):
        return self._touching(data, "pad_plus") & self._touching(data, "pad_minus")

    def _schedule(self):
        """The trial's mocap moves as one step table (one ``mjx.step`` in one scan compiles once): per step
        the move it belongs to, its smooth-step fraction, and whether it is a contact check of the approach.
        Moves: 0 approach (pre-grasp -> grasp), 1 close (stay), 2 lift, then the shake's 3 moves per cycle."""
        cfg = self.config
        quarter = cfg.shake_time / (4 * cfg.shake_cycles)
        shake = [quarter, 2 * quarter, quarter] * cfg.shake_cycles
        seconds = [cfg.approach_time, cfg.close_time, cfg.lift_time, *shake]
        move, fraction, check = [], [], []
        for index, duration in enumerate(seconds):
            steps = max(1, int(round(duration / self.dt)))
            k = np.arange(1, steps + 1)
            move.append(np.full(steps, index))
            fraction.append(_smooth(k / steps) if index != 1 else np.ones(steps))
            check.append((k % CHECK_EVERY == 0) & (index == 0))
        return tuple(jnp.asarray(np.concatenate(x)) for x in (move, fraction, check))

    def _object_in_hand(self, data):
        R_h, p_h = data.xmat[self.hand_body], data.xpos[self.hand_body]
        R_o, p_o = data.xmat[self.object_body], data.xpos[self.object_body]
        return R_h.T @ R_o, R_h.T @ (p_o - p_h)

    def _trial(self, T, quat, opening):
        cfg = self.config
        approach, grasp = T[:3, 2], T[:3, 3]
        pre = grasp - cfg.pregrasp_distance * approach
        top = grasp + jnp.array([0.0, 0.0, cfg.lift_height])
        side = jnp.cross(approach, jnp.array([0.0, 0.0, 1.0]))
        norm = jnp.linalg.norm(side)
        side = jnp.where(norm > 1e-6, side / jnp.maximum(norm, 1e-9), jnp.array([0.0, 1.0, 0.0]))
        left, right = top + cfg.shake_amplitude * side, top - cfg.shake_amplitude * side
        starts = jnp.stack([pre, grasp, grasp] + [top, left, right] * cfg.shake_cycles)
        ends = jnp.stack([grasp, grasp, top] + [left, right, top] * cfg.shake_cycles)
        d = self.settled
        qpos = d.qpos.at[self.free_qpos:self.free_qpos + 3].set(pre).at[self.free_qpos + 3:self.free_qpos + 7].set(quat)
        qpos = qpos.at[jnp.array(self.finger_x)].set(opening)
        qpos = qpos.at[jnp.array(self.finger_z)].set(jnp.polyval(self.coupling, opening))
        d = d.replace(qpos=qpos, qvel=d.qvel.at[self.free_dof:self.free_dof + 6].set(0.0),
                      mocap_pos=d.mocap_pos.at[self.mocap].set(pre), mocap_quat=d.mocap_quat.at[self.mocap].set(quat),
                      ctrl=d.ctrl.at[self.actuator].set(opening))
        close_end = int(self.close_end)

        def body(carry, step):
            d, blocked, hit, grasped, R0, p0 = carry
            k, move, s, check = step
            target = (1 - s) * starts[move] + s * ends[move]
            ctrl = jnp.where(move == 0, opening, -self.open_x)
            d = d.replace(mocap_pos=d.mocap_pos.at[self.mocap].set(target), ctrl=d.ctrl.at[self.actuator].set(ctrl))
            d = mjx.step(self.model, d)  # its contacts are those of the state it stepped from
            blocked = blocked | ((k == 0) & self._touching(d, "pre"))  # the hand appeared in contact
            hit = hit | (check & self._touching(d, "printer"))
            closed = k == close_end  # the fingers have closed: did both pads grasp, and where is the object
            R, p = self._object_in_hand(d)
            grasped = jnp.where(closed, self._holding(d), grasped)
            R0, p0 = jnp.where(closed, R, R0), jnp.where(closed, p, p0)
            return (d, blocked, hit, grasped, R0, p0), None

        move, fraction, check = self.schedule
        steps = (jnp.arange(len(move)), move, fraction, check)
        no = jnp.array(False)
        (d, blocked, hit, grasped, R_before, p_before), _ = jax.lax.scan(
            body, (d, no, no, no, jnp.eye(3), jnp.zeros(3)), steps)
        R_after, p_after = self._object_in_hand(d)
        slip = jnp.linalg.norm(p_after - p_before)
        tilt = jnp.arccos(jnp.clip((jnp.trace(R_before.T @ R_after) - 1) / 2, -1.0, 1.0))
        held = self._holding(d)
        return blocked, hit, grasped, held, slip, tilt

    def compile(self) -> None:
        """Compile the batched trial for ``batch`` trials (minutes; ``run`` does it on first use)."""
        if self._run is None:
            b = self.batch
            shapes = [jax.ShapeDtypeStruct(s, jnp.float32) for s in ((b, 4, 4), (b, 4), (b,))]
            self._run = jax.jit(jax.vmap(self._trial)).lower(*shapes).compile()

    def run(self, poses, widths) -> list[TrialResult]:
        """Trials of the grasps ``poses (B, 4, 4)`` (world frame, metres) opened to ``widths (B,)`` m."""
        poses, widths = np.asarray(poses, np.float64), np.asarray(widths, np.float64)
        if poses.ndim != 3 or poses.shape[1:] != (4, 4) or widths.shape != poses.shape[:1]:
            raise ValueError(f"poses, widths: expected (B, 4, 4) and (B,), got {poses.shape} and {widths.shape}")
        quats = quaternion_wxyz(poses[:, :3, :3])
        openings = np.clip(widths / 2 - self.open_x, -self.open_x, 0.0)
        self.compile()
        results = []
        for start in range(0, len(poses), self.batch):
            chunk = slice(start, start + self.batch)
            n = len(poses[chunk])
            pad = self.batch - n  # every call runs the one compiled batch size
            args = [np.concatenate([a[chunk], np.repeat(a[chunk][:1], pad, axis=0)]) for a in (poses, quats, openings)]
            out = [np.asarray(x)[:n] for x in self._run(*(jnp.asarray(a, jnp.float32) for a in args))]
            results.extend(_outcome(self.config, *row) for row in zip(*out, strict=True))
        return results


def _outcome(cfg: TrialConfig, blocked, hit, grasped, held, slip, tilt) -> TrialResult:
    if blocked:
        return TrialResult(False, Outcome.COLLISION_AT_PREGRASP)
    if hit:
        return TrialResult(False, Outcome.HIT_THE_PRINTER)
    if not grasped:
        return TrialResult(False, Outcome.NOTHING_GRASPED)
    return trial_result(cfg, bool(held), float(slip), float(tilt))

