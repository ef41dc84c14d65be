"""Building blocks for robots made of primitives with MjSpec: links, hinges, servos, finger chains.

Every finger is a serial chain of bodies; each body holds exactly one hinge at its origin (one joint
per body keeps pytorch-kinematics and MuJoCo in agreement) and a capsule along its local +z axis to
the next joint. The last link carries a fingertip site on the tip surface (capsule end).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from envs import physics
from trackrl_core.config_schema import F

JOINT = mujoco.mjtJoint.mjJNT_HINGE
CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
BOX = mujoco.mjtGeom.mjGEOM_BOX
CYLINDER = mujoco.mjtGeom.mjGEOM_CYLINDER
SPHERE = mujoco.mjtGeom.mjGEOM_SPHERE

ARM_RGBA = (0.85, 0.85, 0.88, 1.0)
HAND_RGBA = (0.15, 0.15, 0.17, 1.0)
TIP_RGBA = (0.9, 0.5, 0.2, 1.0)


def axis_angle_quat(axis, angle: float) -> list[float]:
    """MuJoCo quaternion (w, x, y, z) of a rotation by ``angle`` about ``axis``."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return [math.cos(angle / 2), *(math.sin(angle / 2) * axis)]


def mat_quat(columns) -> list[float]:
    """Quaternion of the rotation whose columns are the given three axes (child axes in parent)."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(columns, dtype=float).T.reshape(-1).copy())
    return quat.tolist()


def capsule(body: mujoco.MjsBody, a, b, radius: float, mass: float, kind: str,
            rgba=HAND_RGBA, name: str = "") -> mujoco.MjsGeom:
    """A capsule from point ``a`` to point ``b`` (body frame) with the contact params of ``kind``."""
    geom = body.add_geom(type=CAPSULE, fromto=[*a, *b], size=[radius, 0, 0], rgba=list(rgba))
    if name:
        geom.name = name
    geom.mass = mass
    physics.set_contact(geom, kind)
    return geom


def box(body: mujoco.MjsBody, pos, half, mass: float, kind: str, rgba=HAND_RGBA,
        name: str = "", quat=(1, 0, 0, 0)) -> mujoco.MjsGeom:
    geom = body.add_geom(type=BOX, pos=list(pos), size=list(half), rgba=list(rgba), quat=list(quat))
    if name:
        geom.name = name
    geom.mass = mass
    physics.set_contact(geom, kind)
    return geom


def hinge(body: mujoco.MjsBody, name: str, axis, lo: float, hi: float, damping: float,
          armature: float, frictionloss: float = 0.0) -> mujoco.MjsJoint:
    joint = body.add_joint(name=name, type=JOINT, axis=list(axis), range=[lo, hi], limited=True,
                           damping=damping, armature=armature, frictionloss=frictionloss)
    physics.set_limit(joint)
    return joint


def servo(spec: mujoco.MjSpec, joint: mujoco.MjsJoint, kp: float, kv: float,
          torque: float) -> mujoco.MjsActuator:
    """A position servo on ``joint`` named like the joint; ctrl range = joint range; torque limit."""
    act = spec.add_actuator(name=joint.name, target=joint.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_position(kp=kp, kv=kv)
    act.ctrlrange = list(joint.range)
    act.ctrllimited = True
    act.forcerange = [-torque, torque]
    act.forcelimited = True
    return act


# ``gains`` of add_finger, read from a hand robot's yaml (``robot.hand_gains``): part of its module's KEYS
HAND_GAINS_KEYS = tuple(F(f"hand_gains.{k}", 0.0) for k in ("kp", "kv", "torque", "damping", "armature"))


@dataclass
class FingerJoint:
    name: str
    axis: tuple            # hinge axis in the link's frame
    lo: float
    hi: float
    offset: float          # distance along the parent link's +z from the previous joint to this one


def add_finger(spec: mujoco.MjSpec, parent: mujoco.MjsBody, base_pos, base_quat,
               joints: list[FingerJoint], tip_length: float, radius: float, tip_site: str,
               link_mass: float, gains: dict, actuated: list[bool] | None = None,
               tip_radius: float | None = None) -> list[mujoco.MjsJoint]:
    """A serial finger: joint i sits ``joints[i].offset`` beyond joint i-1 along the link's +z.

    ``tip_length`` runs from the last joint to the tip surface, where ``tip_site`` is placed.
    ``gains``: kp, kv, torque, damping, armature. ``actuated[i]`` False leaves joint i without a servo
    (SVH followers, driven by an equality constraint instead). Returns the joints.
    """
    actuated = actuated or [True] * len(joints)
    tip_radius = tip_radius or radius
    made = []
    body = parent
    for i, fj in enumerate(joints):
        pos = list(base_pos) if i == 0 else [0.0, 0.0, fj.offset]
        quat = list(base_quat) if i == 0 else [1.0, 0.0, 0.0, 0.0]
        body = body.add_body(name=fj.name + "_link", pos=pos, quat=quat)
        body.gravcomp = 1.0
        joint = hinge(body, fj.name, fj.axis, fj.lo, fj.hi, gains["damping"], gains["armature"])
        made.append(joint)
        if actuated[i]:
            servo(spec, joint, gains["kp"], gains["kv"], gains["torque"])
        length = joints[i + 1].offset if i + 1 < len(joints) else tip_length - tip_radius
        r = radius if i + 1 < len(joints) else tip_radius
        if length > 1e-6:
            capsule(body, (0, 0, 0), (0, 0, length), r, link_mass, "hand")
        else:  # a knuckle with no length (two joints at one point): a small sphere for inertia
            geom = body.add_geom(type=SPHERE, size=[r, 0, 0], rgba=list(HAND_RGBA))
            geom.mass = link_mass * 0.3
            physics.set_contact(geom, "hand")
    body.add_site(name=tip_site, pos=[0.0, 0.0, tip_length], size=[0.004, 0, 0], rgba=list(TIP_RGBA))
    return made
