"""Robot registry: a robot yaml's ``module`` names the module whose ``make_robot(cfg)`` builds it.

That module also declares the rules of the yaml's keys (``KEYS``: :mod:`envs.robots.spec`), which
:func:`trackrl_core.validation.validate` checks when a stage's config is composed, and
:func:`load_robot` again before it builds the robot. The built-in robots are the modules in
``envs/robots`` that define ``make_robot`` and ``KEYS``, each with its config ``conf/robot/<name>.yaml``
(``tests/test_registry.py``, ``tests/test_robots_spec.py`` sweep :func:`known_robots`); a robot
elsewhere (a test's own, a user's package) is one module plus one yaml on Hydra's search path,
shared files untouched.
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from pathlib import Path

from envs.robots.spec import RobotSpec
from trackrl_core.errors import ConfigError
from trackrl_core.stage import to_dict
from trackrl_core.validation import validate

_PKG = Path(__file__).resolve().parent


def known_robots() -> list[str]:
    """Names of the built-in robot modules (those in ``envs/robots`` defining ``make_robot`` and ``KEYS``), sorted."""
    names = [i.name for i in pkgutil.iter_modules([str(_PKG)]) if not i.name.startswith("_")]
    return sorted(n for n in names if _is_robot(importlib.import_module(f"envs.robots.{n}")))


def _is_robot(module) -> bool:
    """A robot module: its ``make_robot`` and its ``KEYS`` (this registry's ``make_robot`` is not one)."""
    return hasattr(module, "make_robot") and hasattr(module, "KEYS")


def load_robot(cfg) -> RobotSpec:
    """The validated RobotSpec for a robot config (``cfg.robot`` of a composed Hydra config)."""
    cfg = _with_module(to_dict(cfg))
    module = cfg["module"]
    try:
        found = importlib.import_module(module)
    except ImportError as e:
        raise ConfigError(f"robot.module={module!r}: does not import ({e}); built-in robots: {known_robots()}") from None
    validate({"robot": cfg}, ["robot"], probe=False)   # its KEYS, as at compose time (an env built from a bare compose)
    robot = dataclasses.replace(found.make_robot(cfg), module=module)
    return robot.validate()


def _with_module(cfg) -> dict:
    """``cfg`` naming its module. A run config saved before robot yamls named their module (a kept
    model's ``.hydra/config.yaml``) gets the built-in robot module of its ``name``."""
    if isinstance(cfg, dict) and cfg.get("module"):
        return cfg
    name = cfg.get("name") if isinstance(cfg, dict) else None
    known = known_robots()
    if name not in known:
        raise ConfigError(f"robot {name!r}: no robot.module naming its code, and no built-in robot of that "
                          f"name; built-in robots: {known} (each is envs/robots/<name>.py + conf/robot/<name>.yaml)")
    return {**cfg, "module": f"envs.robots.{name}"}


def robot_config(name: str, overrides=()) -> dict:
    """``conf/robot/<name>.yaml`` as a plain dict with dotlist overrides (``["hand_gains.kp=30"]``),
    the same values Hydra's ``robot=<name> robot.x=...`` gives; for tests and scripts."""
    from omegaconf import OmegaConf

    from trackrl_core.stage import CONF_DIR

    path = CONF_DIR / "robot" / f"{name}.yaml"
    if not path.exists():
        raise ConfigError(f"robot={name!r}: no config {path}; known robots: {known_robots()}")
    cfg = OmegaConf.merge(OmegaConf.load(path), OmegaConf.from_dotlist(list(overrides)))
    return to_dict(cfg)
