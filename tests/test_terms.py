"""The one term loader (envs/terms.py) behind rewards, the task's observation terms and its
terminations: each bad term is one ConfigError naming its key (``<group>.<name>``) and the yaml it
comes from, raised on the env's reset state while the env is built; good terms load as :class:`Term`."""

from __future__ import annotations

import pytest
import torch

from envs.env import make_env
from envs.observations import bind_task_terms
from envs.rewards import RewardManager
from envs.terminations import Terminations
from envs.terms import REWARD, TERMINATION, Term, load_term
from trackrl_core.errors import ConfigError

torch.set_num_threads(1)
N = 2


class Forgetful:
    """A stateful reward term (it has reset) that shows the critic nothing."""

    def __init__(self, env):
        self.best = torch.zeros(env.num_envs)

    def __call__(self, env):
        return torch.zeros(env.num_envs)

    def reset(self, env_ids):
        self.best[env_ids] = 0.0


def closeness_as_float(env):
    """A termination term of the wrong type: float where the env needs bool."""
    return env.task.goal_dist


@pytest.fixture(scope="module")
def env():
    return make_env(["task=grasp_lift", "reward=dense", f"num_envs={N}"])


def energy(**over):
    return {"func": "envs.rewards:joint_speed_l1", "weight": -1.0, "params": {"part": "arm"}, **over}


@pytest.mark.parametrize("spec,match", [
    (energy(func="envs.rewards:nope"), r"reward\.terms\.e \(reward=dense\): cannot import term func 'envs\.rewards:nope'"),
    (energy(func="envs.rewards"), r"reward\.terms\.e \(reward=dense\): cannot import.*expected 'module:attr'"),
    (energy(params={"part": "arm", "gain": 2}), r"reward\.terms\.e \(reward=dense\): bad params .*'gain'"),
    (energy(params={"part": "leg"}), r"reward\.terms\.e \(reward=dense\): joint_speed: part must be 'arm' or 'hand'"),
    (energy(params=[1]), r"reward\.terms\.e \(reward=dense\): params must be a mapping"),
    (energy(wieght=1.0), r"reward\.terms\.e \(reward=dense\): unknown keys \['wieght'\]"),
    (energy(weight="heavy"), r"reward\.terms\.e \(reward=dense\): weight must be a number"),
    ({"func": "envs.rewards:near_goal"}, r"reward\.terms\.e \(reward=dense\): expected .*weight"),
    ({"func": f"{__name__}:Forgetful", "weight": 1.0},
     r"reward\.terms\.e \(reward=dense\): Forgetful keeps per-world state .* \(critic_state\)"),
    # a term of another task: one clear error, not an AttributeError at the first step
    ({"func": "envs.tasks.cabinet:drawer_open", "weight": 1.0},
     r"reward\.terms\.e \(reward=dense\): envs\.tasks\.cabinet:drawer_open fails on the reset state: "
     r"AttributeError: .*drawer_opening"),
])
def test_a_bad_reward_term_is_one_error_naming_its_key(env, spec, match):
    with pytest.raises(ConfigError, match=match):
        RewardManager(env, {**env.cfg["reward"], "terms": {"e": spec}})


def test_a_bad_task_reward_term_names_the_task_yaml(env):
    task_terms = {**env.cfg["reward"]["task_terms"], "lift": {"func": "envs.rewards:lift_height", "weight": 1.0,
                                                              "params": {"height": 0.1}}}
    with pytest.raises(ConfigError, match=r"reward\.task_terms\.lift \(task/grasp_lift\.yaml\): bad params"):
        RewardManager(env, {**env.cfg["reward"], "task_terms": task_terms})


@pytest.mark.parametrize("spec,match", [
    ({"func": "envs.rewards:nope"}, r"cannot import term func 'envs\.rewards:nope'"),
    ({"func": "envs.tasks.base:off_table", "params": {"margin": 0.1}}, r"bad params \{'margin': 0\.1\}"),
    ({"func": f"{__name__}:closeness_as_float"},
     r"\S+:closeness_as_float returned torch\.float32 \[2\]; expected bool \[N\] \(N = 2\)"),
    ({"func": "envs.tasks.lift_throw:off_table_outside_bin"},
     r"envs\.tasks\.lift_throw:off_table_outside_bin fails on the reset state: AttributeError: .*in_bin"),
    ({"func": "envs.rewards:LiftBonus"}, r"envs\.rewards:LiftBonus is a class; only reward terms may keep per-world state"),
    ({"func": "envs.tasks.base:off_table", "weight": 1.0}, r"unknown keys \['weight'\]"),
])
def test_a_bad_termination_term_is_one_error_naming_its_key(env, spec, match):
    with pytest.raises(ConfigError, match=r"task\.terminations\.off_table \(task/grasp_lift\.yaml\): " + match):
        Terminations(env, {"off_table": spec})


def test_a_bad_observation_term_names_its_group(env):
    bad = {"policy": {}, "critic": {"bin": {"func": "envs.tasks.lift_throw:bin_position", "unit": "m"}}}
    with pytest.raises(ConfigError, match=r"task\.observations\.critic\.bin \(task/grasp_lift\.yaml\): .*"
                                          r"AttributeError: .*bin_pos"):
        bind_task_terms(env, bad)
    with pytest.raises(ConfigError, match=r"task\.observations\.policy\.x \(task/grasp_lift\.yaml\): expected "
                                          r".*unit: what the values are"):
        bind_task_terms(env, {"policy": {"x": {"func": "envs.tasks.lift_throw:bin_position"}}, "critic": {}})


def test_terms_load_as_one_type(env):
    fn = load_term(env, energy(), REWARD, "reward.terms.energy", "reward=dense")
    assert fn == Term("energy", fn.func, {"part": "arm"}, weight=-1.0)
    assert torch.equal(fn(env), env.joint_speed("arm").abs().sum(-1))
    cls = load_term(env, {"func": "envs.rewards:LiftBonus", "weight": 300.0, "params": {"threshold": 0.2}},
                    REWARD, "reward.terms.bonus", "reward=dense")
    assert cls.stateful and cls.params == {} and cls.func.threshold == 0.2   # built once with its params
    off = load_term(env, {"func": "envs.tasks.base:off_table"}, TERMINATION, "task.terminations.off", "t.yaml")
    assert off(env).dtype == torch.bool and not off.stateful
    assert [t.name for t in env.rewards.reward_terms] == env.rewards.names
    assert [name for name, _ in env.rewards.stateful] == ["fingertip_delta", "lift_bonus", "keypoint_delta"]


def test_the_env_refuses_a_bad_termination_while_it_is_built():
    with pytest.raises(ConfigError, match=r"task\.terminations\.off_table \(task/lift_throw\.yaml\): "
                                          r"envs\.rewards:near_goal returned torch\.float32"):
        make_env(["task=lift_throw", "task.terminations.off_table.func=envs.rewards:near_goal", f"num_envs={N}"])
