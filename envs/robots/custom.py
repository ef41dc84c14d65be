"""A robot read from an MJCF file: ``robot=custom robot.mjcf=<path> robot.keypoints=[...]``.

The file must hold one arm+hand with the arm base body ``arm_base`` under the world body, hinge
joints, and one actuator per action (position servos recommended). ``robot.arm_joints`` names the
arm's joints (their actuators take delta actions); every other joint is a hand joint and every
actuator driving one is a hand action. Keypoint sites, palm body and home pose come from the config.
Any robot of this package can be exported to such a file with ``robot.build().to_xml()``.
"""

from __future__ import annotations

from pathlib import Path

import mujoco

from envs.robots.spec import ROBOT_KEYS, RobotSpec, parse_keypoints
from trackrl_core.config_schema import OPT, F, M, S, Ss
from trackrl_core.errors import ConfigError

# the rules of its yaml's keys (trackrl_core/config_schema.py); mjcf is ??? in the yaml until given
KEYS = ROBOT_KEYS + (S("mjcf", file=True), Ss("arm_joints"), M("home_qpos"), F("home_qpos.*", **OPT))


def make_robot(cfg: dict) -> RobotSpec:
    where = "conf/robot/custom.yaml"
    raw = cfg["mjcf"]
    path = Path(str(raw)).expanduser()
    if not path.is_file():
        raise ConfigError(f"robot.mjcf={str(raw)!r}: no such file")

    def builder() -> mujoco.MjSpec:
        try:
            return mujoco.MjSpec.from_file(str(path))
        except Exception as e:  # parse errors surface as ValueError from MuJoCo
            raise ConfigError(f"robot.mjcf={str(path)!r} could not be read: {e}") from None

    spec = builder()
    try:
        model = spec.compile()
    except Exception as e:
        raise ConfigError(f"robot.mjcf={str(path)!r} failed to compile: {e}") from None
    arm = [str(j) for j in cfg["arm_joints"]]
    joints = [model.joint(i).name for i in range(model.njnt)
              if int(model.jnt_type[i]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))]
    missing = [j for j in arm if j not in joints]
    if missing:
        raise ConfigError(f"robot.arm_joints {missing} are not joints of {path}; it has {joints}")
    acts = [model.actuator(i).name for i in range(model.nu)]
    act_joint = {model.actuator(i).name: model.joint(model.actuator_trnid[i, 0]).name
                 for i in range(model.nu)
                 if int(model.actuator_trntype[i]) == int(mujoco.mjtTrn.mjTRN_JOINT)}
    if "arm_base" not in [model.body(i).name for i in range(model.nbody)]:
        raise ConfigError(f"robot.mjcf={str(path)!r}: needs a body named 'arm_base' (the arm base "
                          "under the world body)")
    base = model.body("arm_base")
    home = {j: 0.0 for j in joints} | {str(k): float(v) for k, v in cfg["home_qpos"].items()}
    return RobotSpec(
        name="custom", keypoints=parse_keypoints(cfg["keypoints"], where),
        arm_joints=arm, hand_joints=[j for j in joints if j not in arm],
        arm_actuators=[a for a in acts if act_joint.get(a) in arm],
        hand_actuators=[a for a in acts if act_joint.get(a) not in arm],
        arm_speed=float(cfg["arm_speed"]), home_qpos=home,
        base_pos=tuple(float(v) for v in base.pos), base_quat=tuple(float(v) for v in base.quat),
        palm_body=str(cfg["palm_body"]), builder=builder,
        source=str(path))
