"""The scripted grasps of each robot, ``conf/grasp_check/<robot>.yaml`` (found and checked by
``envs/grasp_check.py``; the reset curriculum, ``envs/pregrasp.py``, starts episodes from them)."""

from __future__ import annotations

from omegaconf import OmegaConf

from trackrl_core.errors import ConfigError
from trackrl_core.stage import CONF_DIR, to_dict

GRASP_DIR = CONF_DIR / "grasp_check"


def load_grasps(robot: str) -> dict:
    """``conf/grasp_check/<robot>.yaml`` as {object: grasp}."""
    path = GRASP_DIR / f"{robot}.yaml"
    if not path.exists():
        raise ConfigError(f"grasp check: no grasps for robot {robot!r} ({path} missing)")
    return to_dict(OmegaConf.load(path))["grasps"]
