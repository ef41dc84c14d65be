"""Robot registry: every module in ``envs/robots`` that defines ``make_robot(cfg)`` is a robot.

Its name is the module name and its config is ``conf/robot/<name>.yaml``; adding a robot is one
module plus one yaml, nothing else changes (``tests/test_robots_registry.py`` sweeps them all).
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

from envs.robots.spec import RobotSpec
from trackrl.core.errors import ConfigError
from trackrl.core.stage import to_dict

_PKG = Path(__file__).resolve().parent
_NOT_ROBOTS = {"spec", "registry", "parts", "kinematics", "scripted", "render", "xarm7"}


def known_robots() -> list[str]:
    """Names of all robot modules (those defining ``make_robot``), sorted."""
    names = []
    for info in pkgutil.iter_modules([str(_PKG)]):
        if info.name in _NOT_ROBOTS or info.name.startswith("_"):
            continue
        if hasattr(importlib.import_module(f"envs.robots.{info.name}"), "make_robot"):
            names.append(info.name)
    return sorted(names)


def load_robot(cfg) -> RobotSpec:
    """The validated RobotSpec for a robot config (``cfg.robot`` of a composed Hydra config)."""
    cfg = to_dict(cfg)
    name = cfg.get("name") if isinstance(cfg, dict) else None
    known = known_robots()
    if name not in known:
        raise ConfigError(f"robot.name={name!r} is not a known robot; known robots: {known} "
                          f"(each is envs/robots/<name>.py + conf/robot/<name>.yaml)")
    for key in ("keypoints", "arm_speed", "max_lr"):
        if key not in cfg:
            raise ConfigError(f"conf/robot/{name}.yaml: missing key robot.{key}")
    robot = importlib.import_module(f"envs.robots.{name}").make_robot(cfg)
    return robot.validate()


def robot_config(name: str, overrides=()) -> dict:
    """``conf/robot/<name>.yaml`` as a plain dict with dotlist overrides (``["hand_gains.kp=30"]``),
    the same values Hydra's ``robot=<name> robot.x=...`` gives; for tests and scripts."""
    from omegaconf import OmegaConf

    from trackrl.core.stage import CONF_DIR

    path = CONF_DIR / "robot" / f"{name}.yaml"
    if not path.exists():
        raise ConfigError(f"robot={name!r}: no config {path}; known robots: {known_robots()}")
    cfg = OmegaConf.merge(OmegaConf.load(path), OmegaConf.from_dotlist(list(overrides)))
    return to_dict(cfg)
