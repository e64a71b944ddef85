"""The pipeline's gripper (``selgrasp.robot.grippers``) as a MuJoCo body: the same collision parts, the same
finger motion, force-limited closing; free-floating (mocap + weld) for grasp trials.

Each finger body slides along the closing axis (x) and along the approach (z); a joint equality couples z to x
with a quartic fitted to ``GripperModel.finger_offset`` (for the 2F-140 the pads stay parallel and rise on the
R = 0.1 m arc as they close), another makes the -x finger mirror the +x one. One position actuator drives the
+x finger's x joint with its force capped (``CLOSING_FORCE``): it closes until the pads squeeze the object.
Pads: friction 0.9, condim 4, stiffer contacts (FACTS.md section 5).
"""

from __future__ import annotations

import mujoco
import numpy as np
import trimesh

from ..robot.gripper import GripperModel

CLOSING_FORCE = 60.0  # N, within the 2F-140's 10-125 N
PAD_FRICTION = 0.9
PAD_TORSION = 0.03  # m: torsional friction of the soft pads (a rubber pad's contact patch resists pivoting)
HAND_MASS = 1.0  # kg (FACTS.md section 2)


def _box(mesh: trimesh.Trimesh):
    """(centre, half extents) when the mesh is an axis-aligned box, else None."""
    low, high = mesh.bounds
    corners = np.all(np.isclose(mesh.vertices, low, atol=1e-7) | np.isclose(mesh.vertices, high, atol=1e-7))
    return ((low + high) / 2, (high - low) / 2) if len(mesh.vertices) == 8 and corners else None


def _add_part(spec, body, mesh: trimesh.Trimesh, name: str, rgba, friction=0.6, pad=False, boxes=False):
    box = _box(mesh) if boxes else None
    if box is not None:
        g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=box[0].tolist(), size=box[1].tolist(), name=name,
                          rgba=rgba)
    else:
        m = spec.add_mesh(name=f"{name}_mesh")
        m.uservert = np.asarray(mesh.vertices, np.float32).reshape(-1).tolist()
        g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=m.name, name=name, rgba=rgba)
    g.friction = [PAD_FRICTION if pad else friction, PAD_TORSION if pad else 0.005, 0.0001]
    if pad:
        g.condim, g.solref = 4, [0.01, 1.0]
    return g


def add_hand(spec: mujoco.MjSpec, parent, gripper: GripperModel, prefix: str = "gripper", pos=(0, 0, 0),
             quat=(1, 0, 0, 0), boxes: bool = False):
    """Add the hand body ``<prefix>`` (its frame = the grasp frame) under ``parent`` at ``pos``/``quat``
    (wxyz), with finger joints, couplings and the closing actuator ``<prefix>_close``; returns the body.
    ``boxes``: parts that are axis-aligned boxes become box geoms, not meshes (for MJX)."""
    hand = parent.add_body(name=prefix, pos=list(pos), quat=list(quat), gravcomp=1.0)  # held up by its carrier
    grey, pad_rgba = [0.3, 0.3, 0.32, 1], [0.15, 0.15, 0.15, 1]
    for k, part in enumerate(gripper.fixed_parts):
        g = _add_part(spec, hand, part, f"{prefix}_body{k}", grey, boxes=boxes)
        g.density = HAND_MASS / sum(p.volume for p in gripper.fixed_parts)
    open_width = gripper.max_width
    offset = np.asarray(gripper.finger_offset(np.array([open_width])))[0]
    widths = np.linspace(0.0, open_width, 50)
    table = np.asarray(gripper.finger_offset(widths))
    q_x = table[:, 0] - offset[0]  # finger x travel from open (<= 0)
    coefficients = np.polynomial.polynomial.polyfit(q_x, table[:, 2] - offset[2], 4)
    for side, sign in (("plus", 1.0), ("minus", -1.0)):
        finger = hand.add_body(name=f"{prefix}_finger_{side}", pos=[sign * offset[0], offset[1], offset[2]],
                               gravcomp=1.0)
        for axis, name, limits in (([sign, 0, 0], "x", [-offset[0], 0.0]), ([0, 0, 1], "z", [-0.05, 0.05])):
            joint = finger.add_joint(name=f"{prefix}_{side}_{name}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis,
                                     range=limits, damping=5.0, armature=0.01)
            joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        for k, part in enumerate(gripper.finger_parts):
            mesh = part.copy()
            if sign < 0:
                mesh.vertices[:, 0] *= -1
                mesh.invert()
            g = _add_part(spec, finger, mesh, f"{prefix}_{side}_part{k}", pad_rgba, pad=k == 0, boxes=boxes)
            g.density = 1000.0
        spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name=f"{prefix}_{side}_coupling", name1=f"{prefix}_{side}_z",
                          name2=f"{prefix}_{side}_x",
                          data=[*coefficients, *[0.0] * 7], solref=[0.005, 1.0])
    spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=f"{prefix}_minus_x", name2=f"{prefix}_plus_x",
                      data=[0, 1, *[0.0] * 10], solref=[0.005, 1.0])
    act = spec.add_actuator(name=f"{prefix}_close", target=f"{prefix}_plus_x", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_position(kp=2000.0)
    act.forcelimited, act.forcerange = True, [-CLOSING_FORCE, CLOSING_FORCE]
    act.ctrlrange = [-offset[0], 0.0]
    return hand


def add_free_gripper(spec: mujoco.MjSpec, gripper: GripperModel, prefix: str = "gripper",
                     boxes: bool = False) -> None:
    """Add the hand free-floating (gravity compensated), welded to the mocap body ``<prefix>_target``: move
    the mocap to move the hand."""
    target = spec.worldbody.add_body(name=f"{prefix}_target", mocap=True)
    target.add_site(name=f"{prefix}_target_site", size=[0.005, 0.005, 0.005])
    hand = add_hand(spec, spec.worldbody, gripper, prefix, boxes=boxes)
    hand.add_freejoint(name=f"{prefix}_free")
    # stiff as an arm's position control: the hand follows a trial's moves within 2 mm (solref 0.01 s let it
    # lag 17 mm and overshoot 10 mm along the approach, into the bed)
    spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name1=prefix, name2=f"{prefix}_target",
                      objtype=mujoco.mjtObj.mjOBJ_BODY, solref=[0.004, 1.0], solimp=[0.99, 0.999, 0.001, 0.5, 2.0])


def finger_joints(model: mujoco.MjModel, prefix: str = "gripper") -> tuple[list[int], list[int], np.ndarray]:
    """The fingers' qpos addresses and coupling: (x addresses [+x, -x], z addresses [+x, -x], quartic
    coefficients c (5,), lowest power first). A finger at x travel q (m, <= 0 from open) sits at
    z = sum_k c_k q^k: set both to pose the open hand in one state (the equality acts only while stepping)."""
    def address(name):
        return int(model.joint(f"{prefix}_{name}").qposadr[0])

    x = [address(f"{side}_x") for side in ("plus", "minus")]
    z = [address(f"{side}_z") for side in ("plus", "minus")]
    coefficients = np.array(model.equality(f"{prefix}_plus_coupling").data[:5], dtype=np.float64)
    return x, z, coefficients


def set_finger_opening(model: mujoco.MjModel, qpos: np.ndarray, opening: float, prefix: str = "gripper") -> None:
    """Pose both fingers at x travel ``opening`` (m, <= 0 from open) in ``qpos`` (in place), z from the
    coupling (``finger_joints``): the open hand in one state, before any step."""
    x, z, coefficients = finger_joints(model, prefix)
    qpos[x] = opening
    qpos[z] = np.polynomial.polynomial.polyval(opening, coefficients)
