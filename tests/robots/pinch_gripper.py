"""A test-only robot, one module plus one yaml (``tests/conf/robot/pinch_gripper.yaml``), touching no
shared file: a two-finger pinch gripper on the xArm7, built from the same parts as the hands.

Hand frame = flange frame (fingers along +z, palm facing -x, :func:`envs.robots.xarm7.arm_hand_robot`).
Two fingers stand on the palm's top ``jaw_width`` apart, ``left`` on +y and ``right`` on -y, each two
hinges (``<side>_j1`` at the palm, ``<side>_j2`` one link out) that curl it towards the other; 4 servos,
so 7 + 4 = 11 actions. Fingertip sites ``left_tip`` and ``right_tip``. ``jaw_width`` is this robot's
own key, declared in its ``KEYS`` beside the ones every xArm7 + hand robot shares.
"""

from __future__ import annotations

import mujoco

from envs.robots import parts, xarm7
from envs.robots.parts import FingerJoint as J
from trackrl_core.config_schema import Pos

KEYS = xarm7.ARM_HAND_KEYS + parts.HAND_GAINS_KEYS + (Pos("jaw_width"),)

PALM_HALF = (0.02, 0.05, 0.02)
PALM_Z = 0.03              # palm centre above the flange face
LINK = 0.04                # first link's length (j1 to j2)
TIP = 0.035                # j2 to the fingertip surface
CURL = 1.2                 # rad, each joint's range: 0 straight .. CURL curled towards the other finger


def add_hand(spec: mujoco.MjSpec, mount: mujoco.MjsBody, cfg: dict) -> None:
    gains = dict(cfg["hand_gains"])
    half_gap = float(cfg["jaw_width"]) / 2
    palm = mount.add_body(name="palm", pos=[0, 0, PALM_Z])
    palm.gravcomp = 1.0
    parts.box(palm, (0, 0, 0), PALM_HALF, 0.3, "hand", name="palm_geom")
    # about +x a finger's +z turns towards -y: the left finger curls about +x, the right about -x
    for side, y, axis in (("left", half_gap, (1, 0, 0)), ("right", -half_gap, (-1, 0, 0))):
        parts.add_finger(spec, palm, (0, y, PALM_HALF[2]), (1, 0, 0, 0), [
            J(f"{side}_j1", axis, 0.0, CURL, 0.0),
            J(f"{side}_j2", axis, 0.0, CURL, LINK),
        ], tip_length=TIP, radius=0.01, tip_site=f"{side}_tip", link_mass=0.04, gains=gains)


def make_robot(cfg: dict):
    return xarm7.arm_hand_robot(cfg, add_hand, source="tests/robots/pinch_gripper.py")
