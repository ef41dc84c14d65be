"""Wonik Allegro hand (right) on the xArm7, from primitives (dimensions: menagerie ``wonik_allegro``).

Hand frame = flange frame: fingers along +z, palm facing -x, index finger on +y. Fingers ``ff``
(index), ``mf`` (middle), ``rf`` (ring) each have joints ``<f>_j0`` (abduction about x) and
``<f>_j1..3`` (flexion towards the palm side); the thumb ``th_j0`` swings it out in front of the palm
(about z), ``th_j1..3`` flex it towards the fingers. 16 hinges, 16 position servos; fingertip sites
``ff_tip``, ``mf_tip``, ``rf_tip``, ``th_tip`` on the tip surfaces.
"""

from __future__ import annotations

import mujoco

from envs.robots import parts, xarm7
from envs.robots.parts import FingerJoint as J

KEYS = xarm7.ARM_HAND_KEYS + parts.HAND_GAINS_KEYS   # the rules of its yaml's keys (trackrl_core/config_schema.py)

PALM_HALF = (0.0204, 0.0565, 0.0475)
PALM_Z = 0.0575            # palm centre above the flange face (wrist adapter 1 cm)
FINGER_Y = {"ff": 0.0435, "mf": 0.0, "rf": -0.0435}
FLEX = (0, -1, 0)          # rotates +z towards -x: flexion curls the finger over the palm side
ABDUCT = (1, 0, 0)
THUMB_BASE = (-0.0182, 0.0193, -0.0460)
# Thumb base frame: local z = hand +y (thumb direction at j0 = 0), local x = hand z, local y = hand x.
THUMB_QUAT = parts.mat_quat([(0, 0, 1), (1, 0, 0), (0, 1, 0)])


def add_hand(spec: mujoco.MjSpec, mount: mujoco.MjsBody, cfg: dict) -> None:
    gains = dict(cfg["hand_gains"])
    palm = mount.add_body(name="palm", pos=[0, 0, PALM_Z])
    palm.gravcomp = 1.0
    parts.box(palm, (0, 0, 0), PALM_HALF, 0.45, "hand", name="palm_geom")
    parts.capsule(palm, (0, 0, -PALM_Z), (0, 0, -PALM_HALF[2]), 0.03, 0.05, "hand")  # wrist adapter
    for f, y in FINGER_Y.items():
        parts.add_finger(spec, palm, (0, y, PALM_HALF[2]), (1, 0, 0, 0), [
            J(f"{f}_j0", ABDUCT, -0.47, 0.47, 0.0),
            J(f"{f}_j1", FLEX, -0.196, 1.61, 0.0164),
            J(f"{f}_j2", FLEX, -0.174, 1.709, 0.054),
            J(f"{f}_j3", FLEX, -0.227, 1.618, 0.0384),
        ], tip_length=0.041, radius=0.012, tip_site=f"{f}_tip", link_mass=0.035, gains=gains)
    # Thumb: j0 about hand z (local x) swings it from the palm plane out in front of the palm;
    # j1..j3 about hand x at rest (local y) flex it towards the fingers.
    parts.add_finger(spec, palm, THUMB_BASE, THUMB_QUAT, [
        J("th_j0", (1, 0, 0), 0.263, 1.396, 0.0),
        J("th_j1", (0, 1, 0), -0.105, 1.163, 0.03),
        J("th_j2", (0, 1, 0), -0.189, 1.644, 0.0177),
        J("th_j3", (0, 1, 0), -0.162, 1.719, 0.0514),
    ], tip_length=0.055, radius=0.012, tip_site="th_tip", link_mass=0.035, gains=gains)


def make_robot(cfg: dict):
    return xarm7.arm_hand_robot(cfg, add_hand, source="envs/robots/allegro.py", box_grasp=GRASP)

# Scripted grasp (envs/robots/scripted.py): palm centre relative to the box centre, open and closed
# hand poses. Found by `python -m envs.robots.scripted --robot allegro --search 1500` (random
# search over sample_grasp on classic MuJoCo, worst lift over 5 box positions 1 cm apart), rounded;
# checked on mujoco-warp in tests/test_robots_physics.py.
# The fingers hook over the box's far side and under it, the thumb presses it from the wrist side.
FINGER_CLOSE = {"j1": 1.519, "j2": 1.68, "j3": 0.612}
GRASP = {
    "palm_offset": (-0.077, 0.015, 0.108),
    "open": {"th_j0": 1.343, "th_j1": 0.381, "th_j2": 0.375, "th_j3": 0.083},
    "close": {"th_j0": 1.396, "th_j1": 0.508, "th_j2": 1.048, "th_j3": 1.228,
              **{f"{f}_{j}": v for f in ("ff", "mf", "rf") for j, v in FINGER_CLOSE.items()}},
}


def sample_grasp(rng):
    u = lambda lo, hi: float(rng.uniform(lo, hi))
    f1, f2, f3 = u(0.3, 1.6), u(0.3, 1.7), u(0.0, 1.6)
    return {"palm_offset": (u(-0.08, -0.01), u(-0.01, 0.03), u(0.06, 0.11)),
            "open": {"th_j0": u(0.263, 1.396), "th_j1": u(-0.1, 0.6), "th_j2": u(0, 1.0), "th_j3": u(0, 1.0)},
            "close": {"th_j0": 1.396, "th_j1": u(0, 1.1), "th_j2": u(0, 1.6), "th_j3": u(0, 1.7),
                      **{f"{f}_j{i}": v for f in ("ff", "mf", "rf") for i, v in ((1, f1), (2, f2), (3, f3))}}}
