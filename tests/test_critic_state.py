"""The critic sees what the reward remembers (envs/observations.py ``critic_state``).

For every task x reward preset: a world whose records (closest distance so far, bonus paid, hold
counter) differ while its physics is the same must look different to the critic, and other worlds
must not change; the episode time and the lifted flag reach it too; under reward=ours it sees the
target of the next step's r_track (Π_h's prediction, the env's command), the very one that step is
measured against; under reward=amp the older steps of the fingertip window its style reward reads.
"""

from __future__ import annotations

import pytest
import torch

from envs.env import TrackEnv, make_env
from envs.observations import critic_obs, observation_sizes
from trackrl_core.errors import ConfigError
from predictor import predictor_artifact
from trackrl_core.stage import compose, to_dict

from test_run import SMALL_PREDICTOR  # tests/ is on sys.path (pytest rootdir mode)
from test_terms import Forgetful      # a stateful reward term without critic_state

torch.set_num_threads(1)
N = 2
TASKS = ["grasp_lift", "grasp_lift_clutter", "lift_throw", "cabinet"]


def _stepped(env, steps=4, seed=0):
    gen = torch.Generator().manual_seed(seed)
    with torch.inference_mode():
        for _ in range(steps):
            env.step(torch.rand(env.num_envs, env.num_actions, generator=gen) * 2 - 1)
    return env


def _perturbed(t: torch.Tensor) -> torch.Tensor:
    """A copy of ``t`` whose world 0 holds another value (bool: flipped; numbers: moved)."""
    out = t.clone()
    out[0] = ~out[0] if out.dtype == torch.bool else out[0] + 3
    return out


def _assert_world0_differs(env, before):
    after = critic_obs(env)
    assert not torch.equal(after[0], before[0]), "critic observation blind to world 0's changed memory"
    assert torch.equal(after[1], before[1]), "another world's critic observation changed"


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("reward", ["dense", "task"])
def test_records_of_every_stateful_term_reach_the_critic(task, reward):
    env = _stepped(make_env([f"task={task}", f"reward={reward}", f"num_envs={N}"]))
    assert env.rewards.stateful or reward == "task" and task == "cabinet"   # cabinet's sparse terms keep none
    assert critic_obs(env).shape[1] == observation_sizes(env)["critic"]
    for name, term in env.rewards.stateful:
        before, kept = critic_obs(env), term.last
        term.last = _perturbed(kept)
        _assert_world0_differs(env, before)
        term.last = kept
    before, hold = critic_obs(env), env.task.hold
    env.task.hold = _perturbed(hold)
    _assert_world0_differs(env, before)
    env.task.hold = hold


@pytest.mark.parametrize("task", ["grasp_lift", "cabinet"])
def test_episode_time_and_lifted_flag_reach_the_critic(task):
    env = _stepped(make_env([f"task={task}", "reward=task", f"num_envs={N}"]))
    before = critic_obs(env)
    env.episode_length_buf[0] += 50
    _assert_world0_differs(env, before)
    before, lifted = critic_obs(env), env.task.lifted
    env.task.lifted = _perturbed(lifted)
    _assert_world0_differs(env, before)


def test_a_stateful_term_without_critic_state_is_refused():
    cfg = to_dict(compose("env", ["reward=task", f"num_envs={N}"]))
    cfg["reward"]["terms"]["forgetful"] = {"func": f"{Forgetful.__module__}:Forgetful", "weight": 1.0}
    with pytest.raises(ConfigError, match="forgetful.*critic_state"):
        TrackEnv(cfg)


@pytest.fixture(scope="module")
def tiny_predictor(human_motion_overrides):
    return predictor_artifact(compose("predictor_train", human_motion_overrides + SMALL_PREDICTOR +
                                      ["progress=false", "device=cpu"]))


def test_under_ours_the_critic_sees_the_next_tracking_target(tiny_predictor):
    from runners.stage3 import build_env, pi_h_of, predictor_of

    c = to_dict(compose("run", ["reward=ours", f"num_envs={N}", "episode_length=50"]))
    c["reward"]["commands"]["pi_h"]["artifact"] = str(tiny_predictor.path)
    env = build_env(c, "cpu", predictor_of(c))
    pi_h = pi_h_of(env)
    i = env.rewards.names.index("track")
    weight = env.rewards.weights[i] * env.rewards.scale
    gen = torch.Generator().manual_seed(0)
    with torch.inference_mode():
        for _ in range(4):
            obs = env.get_observations()["critic"]
            target = pi_h._pending.clone()                      # k̂ʰ_{t+1}, computed for the critic
            width = 3 * int(env.keypoint_rewarded.sum())
            rewarded = env.keypoint_rewarded
            seen = (target - env.keypoints)[:, rewarded].reshape(N, -1)
            assert torch.allclose(obs[:, -width:], seen)
            env.step(torch.rand(N, env.num_actions, generator=gen) * 2 - 1)
            measured = env.rewards.last_values[i]               # r_track of that step
            expect = -weight * (target - env.keypoints)[:, rewarded].square().sum(dim=(1, 2))
            assert torch.allclose(measured, expect, atol=1e-6)


def test_under_amp_the_critic_sees_the_window_the_next_style_reward_reads():
    # the run config (the preset's algorithm block reads the stage-1 groups); the env ignores the algorithm
    env = _stepped(TrackEnv(compose("run", ["reward=amp", f"num_envs={N}", "device=cpu"])), steps=3)
    window = env.history_groups["fingertip_window"]
    assert critic_obs(env).shape[1] == observation_sizes(env)["critic"]
    assert env.get_observations()["fingertip_window"].shape == (N, observation_sizes(env)["fingertip_window"])
    before, kept = critic_obs(env), window.buf
    window.buf = kept.clone()
    window.buf[0, 1] += 0.05                     # an older step of world 0's window (not the newest)
    _assert_world0_differs(env, before)
    window.buf = kept
