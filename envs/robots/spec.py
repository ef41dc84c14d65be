"""RobotSpec: what a task needs to know about an arm+hand embodiment, and how to put it in a scene.

A robot module defines ``make_robot(cfg) -> RobotSpec`` and ``KEYS``, the rules of its yaml's keys
(:mod:`trackrl_core.config_schema`; those every robot shares: :data:`ROBOT_KEYS`, those of an xArm7 +
hand: :data:`envs.robots.xarm7.ARM_HAND_KEYS`); its yaml (``conf/robot/<name>.yaml`` for the built-in
``envs/robots/<name>.py``) names the module (``module``) and carries the keypoint map, gains and home
pose. ``load_robot(cfg)`` in :mod:`envs.robots.registry` imports ``cfg["module"]``, checks the keys
and validates the result.

Scene assembly. ``RobotSpec.build()`` returns a fresh ``mujoco.MjSpec`` of the robot alone: its world
body holds ``arm_base`` at ``base_pos``/``base_quat`` (canonical table frame: z up, table top z = 0,
object workspace around the origin) and the simulation options of :mod:`envs.physics`.
``RobotSpec.attach_to(scene, prefix)`` attaches that spec into a task's scene spec with MuJoCo's
``MjSpec.attach`` on a frame at the scene origin: bodies, joints, sites, actuators and equality
constraints keep their names, prefixed by ``prefix`` (default "": names exactly as in
``arm_joints``/``hand_joints``/``*_actuators``/keypoint sites). A task then reads them by name::

    scene = mujoco.MjSpec(); physics.apply_options(scene); physics.add_table(scene)
    robot.attach_to(scene)
    model = scene.compile()
    act_ids = [model.actuator(n).id for n in robot.arm_actuators + robot.hand_actuators]

Actions (``action_to_ctrl``): ``a`` in [-1, 1]^num_actions, arm first (in ``arm_actuators`` order)
then hand. Arm: target = previous target + ``arm_speed * dt * a``, clamped to the joint range. Hand:
absolute target, [-1, 1] mapped linearly onto the actuator's ctrl range (= joint range).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable

import mujoco
import numpy as np
import torch

from envs import physics
from trackrl_core.config_schema import L, Pos, S
from trackrl_core.errors import ConfigError

HUMAN_ORDER = ("thumb", "index", "middle", "ring", "little")
# The keys every robot's yaml holds, relative to ``robot`` (``module`` is the schema table's):
# checked when the config is composed (trackrl_core.validation) and when load_robot builds the robot.
# max_lr is read by conf/agent/ppo.yaml (the PPO learning-rate clamp); the keypoint entries by
# parse_keypoints and RobotSpec.validate.
ROBOT_KEYS = (S("name"), Pos("arm_speed"), Pos("max_lr"), S("palm_body"), L("keypoints", length=len(HUMAN_ORDER)))


@dataclass
class KeypointSlot:
    """One human fingertip slot."""

    human: str               # "thumb" | "index" | "middle" | "ring" | "little"
    sites: list[str]         # robot site names averaged to form the slot (1 or more)
    rewarded: bool = True    # False: input to the predictor only (Allegro's synthesised ring)


@dataclass
class RobotSpec:
    name: str
    keypoints: list[KeypointSlot]
    arm_joints: list[str]
    hand_joints: list[str]
    arm_actuators: list[str]
    hand_actuators: list[str]
    arm_speed: float
    home_qpos: dict[str, float]
    base_pos: tuple
    base_quat: tuple
    palm_body: str
    builder: Callable[[], mujoco.MjSpec] = field(repr=False, default=None)
    couplings: list[tuple[str, str, float]] = field(default_factory=list)  # (follower, leader, k)
    source: str = ""         # where the spec came from (module or MJCF path), for error messages
    module: str = ""         # the robot's code (its yaml's ``module``; set by load_robot)
    box_grasp: dict | None = None   # scripted grasp of a 5.5 cm box (envs/robots/scripted.py), if the module has one

    # ----------------------------------------------------------------- scene
    def build(self) -> mujoco.MjSpec:
        """A fresh MjSpec of the robot alone, with trackrl's simulation options."""
        spec = self.builder()
        physics.apply_options(spec)
        return spec

    def attach_to(self, scene: mujoco.MjSpec, prefix: str = "") -> mujoco.MjsFrame:
        """Attach the robot into ``scene`` (names prefixed by ``prefix``); returns the frame used."""
        frame = scene.worldbody.add_frame(name=f"{prefix}robot_frame")
        with warnings.catch_warnings():  # "empty prefix may prevent saving": names are unique here
            warnings.simplefilter("ignore", UserWarning)
            child = self.build()
            child.option.timestep = scene.option.timestep  # the scene's options win anyway
            scene.attach(child, prefix=prefix, frame=frame)
        return frame

    @cached_property
    def model(self) -> mujoco.MjModel:
        """The compiled robot-alone model (cached; for ranges, FK tests, pictures)."""
        try:
            return self.build().compile()
        except Exception as e:  # MuJoCo raises ValueError with its compiler message
            raise ConfigError(f"robot {self.name!r} ({self.source}) failed to compile: {e}") from None

    # --------------------------------------------------------------- actions
    @property
    def num_actions(self) -> int:
        return len(self.arm_actuators) + len(self.hand_actuators)

    @property
    def actuators(self) -> list[str]:
        return self.arm_actuators + self.hand_actuators

    @cached_property
    def ctrl_range(self) -> np.ndarray:
        """(num_actions, 2) ctrl ranges, arm then hand, from the compiled model."""
        return np.array([self.model.actuator(n).ctrlrange for n in self.actuators], dtype=np.float64)

    def home_ctrl(self) -> np.ndarray:
        """Servo targets holding the home pose (hand actuators target their joint's home angle)."""
        m = self.model
        return np.array([self.home_qpos.get(m.joint(m.actuator(n).trnid[0]).name, 0.0)
                         for n in self.actuators])

    def action_to_ctrl(self, action: torch.Tensor, arm_target: torch.Tensor,
                       dt: float = physics.CONTROL_DT) -> torch.Tensor:
        """Servo targets (..., num_actions) from actions; the arm part is the next ``arm_target``."""
        key = (action.dtype, action.device)
        cache = self.__dict__.setdefault("_ctrl_range_on", {})   # one upload per device: a CUDA upload
        rng = cache.get(key)                                      # every control step is a host sync
        if rng is None:
            rng = cache[key] = torch.as_tensor(self.ctrl_range, dtype=action.dtype, device=action.device)
        return action_to_ctrl(action, arm_target, rng[:, 0], rng[:, 1], len(self.arm_actuators),
                              self.arm_speed, dt)

    # ------------------------------------------------------------- keypoints
    @property
    def keypoint_sites(self) -> list[str]:
        """Distinct robot sites used by the keypoint map, in first-use order."""
        return list(dict.fromkeys(s for slot in self.keypoints for s in slot.sites))

    def keypoint_matrix(self) -> np.ndarray:
        """(5, len(keypoint_sites)) averaging weights: slots = W @ site_positions."""
        sites = self.keypoint_sites
        w = np.zeros((len(self.keypoints), len(sites)))
        for i, slot in enumerate(self.keypoints):
            for s in slot.sites:
                w[i, sites.index(s)] = 1.0 / len(slot.sites)
        return w

    @property
    def rewarded(self) -> list[bool]:
        return [slot.rewarded for slot in self.keypoints]

    # ------------------------------------------------------------- checking
    def validate(self) -> "RobotSpec":
        """Raise ConfigError unless names, keypoints and actuators agree with the compiled model."""
        where = f"robot {self.name!r} ({self.source})"
        if [k.human for k in self.keypoints] != list(HUMAN_ORDER):
            raise ConfigError(f"{where}: robot.keypoints must list the 5 human slots in order "
                              f"{list(HUMAN_ORDER)}, got {[k.human for k in self.keypoints]}")
        m = self.model
        for kind, names, count in (("site", self.keypoint_sites, m.nsite),
                                   ("joint", self.arm_joints + self.hand_joints, m.njnt),
                                   ("actuator", self.actuators, m.nu),
                                   ("body", [self.palm_body], m.nbody)):
            known = {getattr(m, kind)(i).name for i in range(count)}
            missing = [n for n in names if n not in known]
            if missing:
                raise ConfigError(f"{where}: {kind}(s) {missing} named in the robot config do not "
                                  f"exist in the model; it has {sorted(known)}")
        if m.nu != self.num_actions:
            raise ConfigError(f"{where}: the model has {m.nu} actuators but the action spec has "
                              f"{self.num_actions} (arm {len(self.arm_actuators)} + hand "
                              f"{len(self.hand_actuators)}); every actuator must be an action")
        for k in self.keypoints:
            if not k.sites:
                raise ConfigError(f"{where}: keypoint slot {k.human!r} names no sites")
        return self


def action_to_ctrl(action: torch.Tensor, arm_target: torch.Tensor, low: torch.Tensor,
                   high: torch.Tensor, num_arm: int, arm_speed: float, dt: float) -> torch.Tensor:
    """Pure, batched: arm = clamp(arm_target + arm_speed*dt*a_arm), hand = low + (a+1)/2 (high-low)."""
    a = action.clamp(-1.0, 1.0)
    arm = torch.clamp(arm_target + arm_speed * dt * a[..., :num_arm], low[:num_arm], high[:num_arm])
    hand = low[num_arm:] + 0.5 * (a[..., num_arm:] + 1.0) * (high[num_arm:] - low[num_arm:])
    return torch.cat([arm, hand], dim=-1)


def parse_keypoints(raw, where: str) -> list[KeypointSlot]:
    """Keypoint slots from config: a list of {human, sites, rewarded?} in human order."""
    try:
        slots = [KeypointSlot(human=str(k["human"]), sites=[str(s) for s in k["sites"]],
                              rewarded=bool(k.get("rewarded", True))) for k in raw]
    except (TypeError, KeyError) as e:
        raise ConfigError(f"{where}: robot.keypoints must be a list of {{human, sites, rewarded}} "
                          f"entries ({e})") from None
    return slots
