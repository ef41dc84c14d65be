"""Registries: every robot, task and reward preset (baseline) in conf/ is picked up by its registry.

Adding a robot, a task or a baseline is one module plus one yaml; these tests fail when a yaml has
no module behind it (or a module no yaml), and when a reward preset names a term that does not import.
"""

import pytest

from envs.robots.registry import known_robots
from envs.terms import resolve
from envs.tasks.registry import known_tasks
from trackrl_core.stage import CONF_DIR, compose, to_dict


def _yamls(group: str) -> set[str]:
    """The group's options; ``_name.yaml`` files are shared keys other options pull in (conf/task/_base.yaml)."""
    return {p.stem for p in (CONF_DIR / group).glob("*.yaml") if not p.stem.startswith("_")}


def test_every_task_yaml_has_a_module_and_back():
    assert _yamls("task") == set(known_tasks())


def test_every_robot_module_has_a_yaml():
    assert set(known_robots()) <= _yamls("robot")
    assert {"allegro", "xhand", "svh"} <= set(known_robots())


@pytest.mark.parametrize("preset", sorted(_yamls("reward")))
def test_every_reward_preset_composes_and_its_terms_import(preset):
    cfg = to_dict(compose("run", [f"reward={preset}"]))
    terms = cfg["reward"]["terms"]
    task_terms = cfg["reward"].get("task_terms") or {}
    assert terms, f"reward={preset} has no terms"
    for name, term in {**task_terms, **terms}.items():
        assert callable(resolve(term["func"], f"reward.terms.{name}.func")), name
        assert isinstance(term["weight"], (int, float)), name
    # the energy penalty is on every preset (paper: "All baselines have an additional reward term
    # penalizing the energy consumed by moving")
    assert any("joint_speed_l1" in t["func"] for t in terms.values()), preset
