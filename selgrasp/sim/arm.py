"""The UR5 in the cell, built from the same DH table as ``selgrasp.robot.ur5`` (so the pipeline's IK drives
it exactly), with the pipeline's gripper on the flange through the same hand-eye mount, and the camera.

Body k (k = 1..6) is DH frame k-1 turned by q_k about its z (the hinge); the constant part of link k,
Tz(d_k) Tx(a_k) Rx(alpha_k), places body k+1, and after link 6 the flange. Links are capsules from each
frame origin to the next. Joints are position-controlled (stiff servos, gravity compensated as a UR
controller does), limits +/- 2 pi. Arm links collide with the world and the objects, not with each other.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..robot import ur5
from ..robot.gripper import GripperModel
from ..robot.mount import HandEyeMount
from ..transforms import quaternion_wxyz
from .gripper import add_hand

SERVO_KP = 3000.0  # N m / rad
SERVO_KV = 2 * np.sqrt(SERVO_KP)  # N m s / rad; command q + SERVO_KV / SERVO_KP * qd to follow without lag


def _link(k: int) -> np.ndarray:
    """Constant part of DH link k (0-based): Tz(d) Tx(a) Rx(alpha)."""
    a, d, alpha = ur5.DH_A[k], ur5.DH_D[k], ur5.DH_ALPHA[k]
    c, s = np.cos(alpha), np.sin(alpha)
    return np.array([[1, 0, 0, a], [0, c, -s, 0], [0, s, c, d], [0, 0, 0, 1.0]])


def add_ur5(spec: mujoco.MjSpec, T_world_base: np.ndarray, gripper: GripperModel, mount: HandEyeMount) -> None:
    """Add the arm (bodies ``ur5_link1..6``, joints and position actuators ``ur5_q1..6``), the hand
    ``gripper`` on the flange and a body ``camera_mount`` at the mount's camera frame."""
    parent = spec.worldbody.add_body(name="ur5_base", pos=T_world_base[:3, 3].tolist(),
                                     quat=quaternion_wxyz(T_world_base[:3, :3]).tolist())
    housing = parent.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.075, 0.04], pos=[0, 0, 0.04],
                              rgba=[0.4, 0.45, 0.5, 1])
    housing.contype, housing.conaffinity = 2, 1  # like the links: not touching them
    place = np.eye(4)
    for k in range(6):
        body = parent.add_body(name=f"ur5_link{k + 1}", pos=place[:3, 3].tolist(),
                               quat=quaternion_wxyz(place[:3, :3]).tolist(), gravcomp=1.0)
        joint = body.add_joint(name=f"ur5_q{k + 1}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                               range=list(ur5.JOINT_LIMITS[k]), damping=20.0, armature=0.1)
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        link = _link(k)
        end = [ur5.DH_A[k], 0.0, ur5.DH_D[k]]
        start = [0.0, 0.0, 0.09 if k == 0 else 0.0]  # the shoulder's capsule starts above the base housing
        if np.linalg.norm(end) > 1e-6:
            g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[*start, *end], size=[ur5.LINK_RADII[k], 0, 0],
                              rgba=[0.55, 0.6, 0.65, 1])
            g.contype, g.conaffinity = 2, 1  # touches the world and objects, not the other links
            g.density = 1000.0
        actuator = spec.add_actuator(name=f"ur5_q{k + 1}", target=f"ur5_q{k + 1}", trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuator.set_to_position(kp=SERVO_KP, kv=SERVO_KV)
        actuator.ctrlrange = list(ur5.JOINT_LIMITS[k])
        parent, place = body, link
    T_link6_gripper = place @ mount.T_flange_gripper  # place = link 6's constant part: the flange
    add_hand(spec, parent, gripper, "gripper", T_link6_gripper[:3, 3],
             quaternion_wxyz(T_link6_gripper[:3, :3]).tolist())
    T_link6_camera = place @ mount.T_flange_camera
    parent.add_body(name="camera_mount", pos=T_link6_camera[:3, 3].tolist(),
                    quat=quaternion_wxyz(T_link6_camera[:3, :3]).tolist())
