"""Robotera XHand (right) on the xArm7, from primitives (dimensions: docs/reference.md §6, third-party URDFs).

Hand frame = flange frame: fingers along +z, palm facing -x, index on +y (the URDF's lateral x axis
becomes our y; finger bases keep the URDF's heights above the wrist). 12 hinges, all servoed:
``thumb_bend_joint`` swings the thumb out in front of the palm, ``thumb_rota_joint1/2`` flex it;
``index_bend_joint`` abducts the index; ``<f>_joint1/2`` flex each finger (f = index, mid, ring,
pinky). Fingertip sites ``<f>_tip`` and ``thumb_tip`` on the tip surfaces.
"""

from __future__ import annotations

import mujoco

from envs.robots import parts, xarm7
from envs.robots.parts import FingerJoint as J

KEYS = xarm7.ARM_HAND_KEYS + parts.HAND_GAINS_KEYS   # the rules of its yaml's keys (trackrl_core/config_schema.py)

FLEX = (0, -1, 0)
FINGER_BASE = {"index": (0.0265, 0.0899), "mid": (0.004, 0.1082), "ring": (-0.016, 0.1052),
               "pinky": (-0.036, 0.1022)}        # (lateral, height above the wrist)
RADIUS = 0.0095
PALM_HALF = (0.016, 0.045, 0.047)
PALM_CENTER = (0.0, -0.004, 0.052)
THUMB_BASE = (-0.018, 0.022, 0.030)
THUMB_QUAT = parts.mat_quat([(0, 0, 1), (1, 0, 0), (0, 1, 0)])  # local z = hand +y (see allegro)


def add_hand(spec: mujoco.MjSpec, mount: mujoco.MjsBody, cfg: dict) -> None:
    gains = dict(cfg["hand_gains"])
    palm = mount.add_body(name="palm", pos=[0, 0, 0.005])
    palm.gravcomp = 1.0
    parts.box(palm, PALM_CENTER, PALM_HALF, 0.55, "hand", name="palm_geom")
    for f, (lat, height) in FINGER_BASE.items():
        joints = [J(f"{f}_joint1", FLEX, 0.0, 1.919, 0.0), J(f"{f}_joint2", FLEX, 0.0, 1.919, 0.0558)]
        if f == "index":
            joints.insert(0, J("index_bend_joint", (1, 0, 0), -0.174, 0.174, 0.0))
        parts.add_finger(spec, palm, (0, lat, height), (1, 0, 0, 0), joints, tip_length=0.0423,
                         radius=RADIUS, tip_site=f"{f}_tip", link_mass=0.04, gains=gains)
    parts.add_finger(spec, palm, THUMB_BASE, THUMB_QUAT, [
        J("thumb_bend_joint", (1, 0, 0), 0.0, 1.832, 0.0),
        J("thumb_rota_joint1", (0, 1, 0), -0.698, 1.745, 0.0),
        J("thumb_rota_joint2", (0, 1, 0), 0.0, 1.745, 0.0553),
    ], tip_length=0.050, radius=0.011, tip_site="thumb_tip", link_mass=0.05, gains=gains)


def make_robot(cfg: dict):
    return xarm7.arm_hand_robot(cfg, add_hand, source="envs/robots/xhand.py", box_grasp=GRASP)


# Scripted grasp (envs/robots/scripted.py), found by `python -m envs.robots.scripted --robot xhand
# --search 1200` (worst lift over 5 box positions 1 cm apart), rounded: the fingers hook the far
# side, the thumb (swung fully out) presses the near side.
GRASP = {
    "palm_offset": (-0.058, 0.026, 0.099),
    "open": {"thumb_bend_joint": 1.018, "thumb_rota_joint1": -0.162, "thumb_rota_joint2": 0.866},
    "close": {"thumb_bend_joint": 1.829, "thumb_rota_joint1": -0.167, "thumb_rota_joint2": 0.589,
              **{f"{f}_joint{i}": v for f in FINGER_BASE for i, v in ((1, 1.802), (2, 1.012))}},
}


def sample_grasp(rng):
    u = lambda lo, hi: float(rng.uniform(lo, hi))
    f1, f2 = u(0.2, 1.9), u(0.2, 1.9)
    return {"palm_offset": (u(-0.09, -0.01), u(-0.01, 0.03), u(0.06, 0.13)),
            "open": {"thumb_bend_joint": u(0.0, 1.832), "thumb_rota_joint1": u(-0.5, 0.8),
                     "thumb_rota_joint2": u(0, 1.0)},
            "close": {"thumb_bend_joint": u(1.2, 1.832), "thumb_rota_joint1": u(-0.3, 1.4),
                      "thumb_rota_joint2": u(0, 1.745),
                      **{f"{f}_joint{i}": v for f in FINGER_BASE for i, v in ((1, f1), (2, f2))}}}
