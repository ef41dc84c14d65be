"""UFactory xArm7 from primitives, with the real kinematics (menagerie ``ufactory_xarm7``, docs/reference.md §6).

Bodies ``arm_base``, ``arm_link1`` .. ``arm_link7``; hinges and position servos ``arm_joint1`` ..
``arm_joint7`` (about each link's local z). The hand mounts on ``arm_link7``'s flange (local +z).
All arm bodies have gravity compensation (the real controller compensates gravity), so the servo
gains only fight contacts and inertia.
"""

from __future__ import annotations

import math

import mujoco

from envs.robots import parts
from envs.robots.spec import ROBOT_KEYS, RobotSpec, parse_keypoints
from trackrl_core.config_schema import OPT, F, Fs, M
from trackrl_core.errors import ConfigError

TWO_PI = 2 * math.pi
RX_NEG = parts.axis_angle_quat((1, 0, 0), -math.pi / 2)
RX_POS = parts.axis_angle_quat((1, 0, 0), math.pi / 2)
IDENT = [1.0, 0.0, 0.0, 0.0]

# (pos in parent, quat in parent, range, kp, kv, torque, damping, mass)
LINKS = [
    ((0, 0, 0.267), IDENT, (-TWO_PI, TWO_PI), 1500, 150, 50, 10, 2.4),
    ((0, 0, 0), RX_NEG, (-2.059, 2.094), 1500, 150, 50, 10, 2.1),
    ((0, -0.293, 0), RX_POS, (-TWO_PI, TWO_PI), 1000, 100, 30, 5, 1.5),
    ((0.0525, 0, 0), RX_POS, (-0.192, 3.927), 1000, 100, 30, 5, 1.3),
    ((0.0775, -0.3425, 0), RX_POS, (-TWO_PI, TWO_PI), 1000, 100, 30, 5, 1.2),
    ((0, 0, 0), RX_POS, (-1.693, math.pi), 800, 80, 20, 2, 1.0),
    ((0.076, 0.097, 0), RX_NEG, (-TWO_PI, TWO_PI), 800, 80, 20, 2, 0.4),
]
ARMATURE = 0.1
JOINTS = [f"arm_joint{i}" for i in range(1, 8)]
FLANGE_LENGTH = 0.02  # the flange disc on link7; the hand mounts at its face
# The keys of a robot :func:`arm_hand_robot` builds, relative to ``robot``: a hand module's KEYS are
# these plus its own (the hand gains of its fingers: parts.HAND_GAINS_KEYS)
ARM_HAND_KEYS = ROBOT_KEYS + (
    Fs("base_pos", length=3), Fs("base_quat", length=4), Fs("home_arm", length=len(JOINTS)),
    M("home_hand"), F("home_hand.*", **OPT))


def add_xarm7(spec: mujoco.MjSpec, base_pos, base_quat) -> mujoco.MjsBody:
    """Add the arm under the world body; return the flange body (``arm_link7``)."""
    base = spec.worldbody.add_body(name="arm_base", pos=list(base_pos), quat=list(base_quat))
    parts.capsule(base, (0, 0, 0.03), (0, 0, 0.2), 0.06, 2.5, "arm", parts.ARM_RGBA)
    parent = base
    for i, (pos, quat, rng, kp, kv, torque, damping, mass) in enumerate(LINKS):
        body = parent.add_body(name=f"arm_link{i + 1}", pos=list(pos), quat=list(quat))
        body.gravcomp = 1.0
        joint = parts.hinge(body, JOINTS[i], (0, 0, 1), rng[0], rng[1], damping, ARMATURE)
        parts.servo(spec, joint, kp, kv, torque)
        _link_geometry(body, i, mass)
        parent = body
    return parent


def _link_geometry(body: mujoco.MjsBody, i: int, mass: float) -> None:
    """Capsules joining each joint to the next (a motor housing along z where they coincide)."""
    r = 0.05 if i < 4 else 0.045
    rgba = parts.ARM_RGBA
    nxt = LINKS[i + 1][0] if i + 1 < len(LINKS) else None
    if nxt is None:  # link7: the flange disc
        parts.capsule(body, (0, 0, -0.03), (0, 0, FLANGE_LENGTH - 0.035), 0.035, mass, "arm", rgba)
        return
    housing = parts.capsule(body, (0, 0, -0.045), (0, 0, 0.045), r, mass * 0.4, "arm", rgba)
    del housing
    if sum(abs(c) for c in nxt) > 1e-9:
        parts.capsule(body, (0, 0, 0), nxt, r * 0.85, mass * 0.6, "arm", rgba)


def arm_hand_robot(cfg: dict, add_hand, source: str, couplings=(), box_grasp: dict | None = None) -> RobotSpec:
    """A RobotSpec of xArm7 + a hand: ``add_hand(spec, mount_body, cfg)`` builds the hand.

    The hand frame (``hand_mount``) is the flange frame: fingers extend along its +z, the palm
    faces its -x. Arm joints home to ``cfg["home_arm"]`` (7 angles), hand joints to ``cfg["home_hand"]``
    (joint -> rad; unnamed joints 0): the robot's whole home pose lives in its yaml. ``box_grasp``:
    the module's scripted box grasp (envs/robots/scripted.py).
    """
    where = f"robot {cfg['name']!r} ({source})"
    base_pos = tuple(float(v) for v in cfg["base_pos"])
    base_quat = tuple(float(v) for v in cfg["base_quat"])

    def builder() -> mujoco.MjSpec:
        spec = mujoco.MjSpec()
        spec.modelname = str(cfg["name"])
        spec.compiler.degree = False  # radians everywhere
        flange = add_xarm7(spec, base_pos, base_quat)
        # Turned 180 deg about the flange axis so that, palm down, the wrist sits above the hand.
        mount = flange.add_body(name="hand_mount", pos=[0, 0, FLANGE_LENGTH], quat=[0, 0, 0, 1])
        mount.gravcomp = 1.0
        add_hand(spec, mount, cfg)
        return spec

    probe = builder()
    joints = [j.name for j in probe.joints]
    acts = [a.name for a in probe.actuators]
    home_arm = [float(v) for v in cfg["home_arm"]]   # 7 of them: ARM_HAND_KEYS
    hand_home = {str(k): float(v) for k, v in cfg["home_hand"].items()}
    unknown = sorted(set(hand_home) - set(joints))
    if unknown:
        raise ConfigError(f"{where}: robot.home_hand names joints {unknown} the hand does not have")
    home = dict(zip(JOINTS, home_arm)) | {j: hand_home.get(j, 0.0) for j in joints if j not in JOINTS}
    return RobotSpec(
        name=str(cfg["name"]), keypoints=parse_keypoints(cfg["keypoints"], where),
        arm_joints=list(JOINTS), hand_joints=[j for j in joints if j not in JOINTS],
        arm_actuators=[a for a in acts if a in JOINTS], hand_actuators=[a for a in acts if a not in JOINTS],
        arm_speed=float(cfg["arm_speed"]), home_qpos=home, base_pos=base_pos, base_quat=base_quat,
        palm_body=str(cfg["palm_body"]), builder=builder, couplings=list(couplings),
        source=source, box_grasp=box_grasp)
