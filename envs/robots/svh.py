"""Schunk SVH (right) on the xArm7, from primitives (kinematics: SCHUNK/FZI svh.urdf.xacro, docs/reference.md §6).

Hand frame = flange frame: fingers along +z, palm facing -x, index on +y. 20 hinges named as in the
URDF (without the ``right_hand_`` prefix); 9 are driven (``LEADERS``) and the other 11 follow a
leader through a joint equality ``follower = k * leader`` (``COUPLINGS``, polycoef; stiff
solref/solimp from :mod:`envs.physics`, measured in tests to hold within 0.02 rad); a leader's servo
has the torque of its whole chain (:func:`chain_torque_factor`).
``robot.coupled: false`` drops the equalities and servos all 20 joints (how the paper counts DoF).
``j5`` curls the ring/pinky side of the palm (body ``palm_outer``) with the thumb opposition.
Fingertip sites ``thumb_tip``, ``index_tip``, ``middle_tip``, ``ring_tip``, ``pinky_tip``: the URDF
tip frames sit 14 mm beyond the distal joint at the pad centre; our sites are on the pad surface
(+ the 8.5 mm pad radius).
"""

from __future__ import annotations

import mujoco

from envs import physics
from envs.robots import parts, xarm7
from envs.robots.parts import FingerJoint as J
from trackrl_core.config_schema import B

KEYS = xarm7.ARM_HAND_KEYS + parts.HAND_GAINS_KEYS + (B("coupled"),)   # its yaml's keys (trackrl_core/config_schema.py)

LEADERS = ["Thumb_Flexion", "Thumb_Opposition", "Index_Finger_Distal", "Index_Finger_Proximal",
           "Middle_Finger_Proximal", "Middle_Finger_Distal", "Ring_Finger", "Pinky", "Finger_Spread"]
COUPLINGS = [("j3", "Thumb_Flexion", 1.01511), ("j4", "Thumb_Flexion", 1.44889),
             ("j5", "Thumb_Opposition", 1.0), ("j14", "Index_Finger_Distal", 1.045),
             ("j15", "Middle_Finger_Distal", 1.0454), ("j12", "Ring_Finger", 1.3588),
             ("j16", "Ring_Finger", 1.42093), ("j13", "Pinky", 1.3588), ("j17", "Pinky", 1.42307),
             ("index_spread", "Finger_Spread", 0.5), ("ring_spread", "Finger_Spread", 0.5)]
LEADER_RANGE = {"Thumb_Flexion": 0.9704, "Thumb_Opposition": 0.9879, "Index_Finger_Distal": 1.334,
                "Index_Finger_Proximal": 0.79849, "Middle_Finger_Proximal": 0.79849,
                "Middle_Finger_Distal": 1.334, "Ring_Finger": 0.98175, "Pinky": 0.98175,
                "Finger_Spread": 0.5829}
RANGE = dict(LEADER_RANGE) | {f: k * LEADER_RANGE[ld] for f, ld, k in COUPLINGS}

FLEX = (0, -1, 0)
TIP = 0.014 + 0.0085
RADIUS = 0.0085
THUMB_BASE = (-0.022, 0.028, 0.028)
# Thumb base frame: local z = hand +y, local x = hand z (as the Allegro thumb), pre-turned 0.6 rad
# out of the palm plane so that opposition 0..0.99 spans the SVH's thumb sweep.
THUMB_QUAT = parts.mat_quat([(0, 0, 1), (1, 0, 0), (0, 1, 0)])


def _j(name, axis=FLEX, offset=0.0):
    return J(name, axis, 0.0, RANGE[name], offset)


def add_hand(spec: mujoco.MjSpec, mount: mujoco.MjsBody, cfg: dict) -> None:
    gains = dict(cfg["hand_gains"])
    coupled = bool(cfg["coupled"])
    act = (lambda names: [n in LEADERS for n in names]) if coupled else (lambda names: None)
    palm = mount.add_body(name="palm", pos=[0, 0, 0.005])
    palm.gravcomp = 1.0
    wrist = palm.add_geom(type=parts.CYLINDER, size=[0.045, 0.0225, 0], pos=[0, 0, 0.0225],
                          rgba=list(parts.HAND_RGBA))
    wrist.mass = 0.35
    physics.set_contact(wrist, "hand")
    parts.box(palm, (0, 0.012, 0.075), (0.017, 0.028, 0.03), 0.2, "hand", name="palm_geom")
    # Ring/pinky side of the palm on j5 (about -z: curls towards the palm front with opposition).
    outer = palm.add_body(name="palm_outer", pos=[0, -0.016, 0.045])
    outer.gravcomp = 1.0
    j5 = parts.hinge(outer, "j5", (0, 0, -1), 0.0, RANGE["j5"], gains["damping"], gains["armature"])
    if not coupled:
        parts.servo(spec, j5, gains["kp"], gains["kv"], gains["torque"])
    parts.box(outer, (0, -0.012, 0.028), (0.017, 0.016, 0.03), 0.15, "hand")

    fingers = [
        (palm, "index", (0, 0.026, 0.110), [_j("index_spread", (-1, 0, 0)), _j("Index_Finger_Proximal"),
                                            _j("Index_Finger_Distal", offset=0.048), _j("j14", offset=0.026)]),
        (palm, "middle", (0, 0.0035, 0.114), [_j("Middle_Finger_Proximal"),
                                              _j("Middle_Finger_Distal", offset=0.050), _j("j15", offset=0.032)]),
        (outer, "ring", (0, -0.003, 0.063), [_j("ring_spread", (1, 0, 0)), _j("Ring_Finger"),
                                             _j("j12", offset=0.050), _j("j16", offset=0.032)]),
        (outer, "pinky", (0, -0.025, 0.055), [_j("Finger_Spread", (1, 0, 0)), _j("Pinky"),
                                              _j("j13", offset=0.0445), _j("j17", offset=0.022)]),
    ]
    for parent, f, base, joints in fingers:
        parts.add_finger(spec, parent, base, (1, 0, 0, 0), joints, tip_length=TIP, radius=RADIUS,
                         tip_site=f"{f}_tip", link_mass=0.03, gains=gains,
                         actuated=act([j.name for j in joints]))
    thumb = [_j("Thumb_Opposition", (1, 0, 0)), _j("Thumb_Flexion", (0, 1, 0), 0.0),
             _j("j3", (0, 1, 0), 0.0485), _j("j4", (0, 1, 0), 0.030)]
    thumb_base = palm.add_body(name="thumb_base", pos=list(THUMB_BASE),
                               quat=parts.axis_angle_quat((0, 0, 1), 0.6))
    parts.add_finger(spec, thumb_base, (0, 0, 0), THUMB_QUAT, thumb, tip_length=0.0275 + 0.01,
                     radius=0.01, tip_site="thumb_tip", link_mass=0.04, gains=gains,
                     actuated=act([j.name for j in thumb]))
    if coupled:
        for follower, leader, k in COUPLINGS:
            eq = spec.add_equality(name=f"couple_{follower}", type=mujoco.mjtEq.mjEQ_JOINT,
                                   name1=follower, name2=leader)
            eq.data[:5] = [0.0, k, 0.0, 0.0, 0.0]
            physics.set_coupling(eq)
        for leader in LEADERS:  # one servo drives the whole chain: give it the chain's torque
            limit = gains["torque"] * chain_torque_factor(leader)
            spec.actuator(leader).forcerange = [-limit, limit]


def chain_torque_factor(leader: str) -> float:
    """1 + sum |k| over the followers of ``leader`` (q_f = k q_leader): its servo's torque limit in
    units of the per-joint ``hand_gains.torque``.

    ``hand_gains`` are per joint, as when every joint is servoed (``coupled: false``; the released
    code servoes all 20 SVH joints). With one servo on the chain's shared coordinate, the same joint
    torques need a generalised force of sum_i k_i tau_i (virtual work), so its limit is scaled. With
    one joint's torque for a chain of three, the grasp search (envs/grasp_check.py) found no grasp
    holding the tomato soup can, gelatin box, potted meat can or pudding box in both mass/friction
    corners; with it, grasps for all six grasp_lift objects. kp and kv stay per-joint: scaling them by 1 + sum k^2 as well made the chain so fast
    that followers lagged their leader by up to 0.076 rad while closing (the joint equality's time
    constant is 2 dt = 16.7 ms at dt 1/120), against 0.026 rad with them unscaled.
    """
    return 1.0 + sum(abs(k) for f, ld, k in COUPLINGS if ld == leader)


def make_robot(cfg: dict):
    couplings = COUPLINGS if cfg["coupled"] else ()
    return xarm7.arm_hand_robot(cfg, add_hand, source="envs/robots/svh.py", couplings=couplings,
                                box_grasp=GRASP)


# Scripted grasp (envs/robots/scripted.py): found by `python -m envs.robots.scripted --robot svh
# --search 1500` (seed 0; worst lift 0.181 m over 5 box positions 1 cm apart, coupled hand, classic
# MuJoCo at dt 1/120), rounded. Followers get k * leader so the uncoupled hand takes the same shape.
_CLOSE = {"Thumb_Opposition": 0.711, "Thumb_Flexion": 0.749, "Index_Finger_Proximal": 0.470,
          "Index_Finger_Distal": 0.355, "Middle_Finger_Proximal": 0.623, "Middle_Finger_Distal": 0.849,
          "Ring_Finger": 0.509, "Pinky": 0.980, "Finger_Spread": 0.033}
GRASP = {
    "palm_offset": (-0.074, 0.012, 0.065),
    "open": {"Thumb_Opposition": 0.711, "j5": 0.711, "Thumb_Flexion": 0.196},
    "close": _CLOSE | {f: k * _CLOSE[ld] for f, ld, k in COUPLINGS},
}


def sample_grasp(rng):
    u = lambda lo, hi: float(rng.uniform(lo, hi))
    opp = u(0.5, 0.9879)
    close = {"Thumb_Opposition": opp, "Thumb_Flexion": u(0.2, 0.9704),
             "Index_Finger_Proximal": u(0.2, 0.79849), "Index_Finger_Distal": u(0.2, 1.334),
             "Middle_Finger_Proximal": u(0.2, 0.79849), "Middle_Finger_Distal": u(0.2, 1.334),
             "Ring_Finger": u(0.2, 0.98175), "Pinky": u(0.2, 0.98175), "Finger_Spread": u(0, 0.3)}
    close |= {f: k * close[ld] for f, ld, k in COUPLINGS}   # uncoupled hands get the same shape
    return {"palm_offset": (u(-0.09, -0.0), u(-0.02, 0.03), u(0.06, 0.13)),
            "open": {"Thumb_Opposition": opp, "j5": opp, "Thumb_Flexion": u(0, 0.4)},
            "close": close}
