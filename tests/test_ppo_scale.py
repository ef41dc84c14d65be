"""PPO at the released code's scale (runners/ppo.py): reward scale, value normalisation, bounds loss."""

from __future__ import annotations

import pytest
import torch
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict

from runners.models import PointNetMLPModel
from runners.ppo import ACTION_SOFT_BOUND, CappedLrPPO
from runners.train import train
from trackrl_core.stage import compose, to_dict

torch.set_num_threads(1)
N, T, O, P, DP, DC, A = 32, 8, 1, 100, 12, 5, 4
GROUPS = {"actor": ["policy", "cloud"], "critic": ["policy", "cloud", "critic"]}
GAUSS = {"class_name": "GaussianDistribution", "init_std": 1.0, "std_type": "log"}


def _obs(g):
    return TensorDict({"policy": torch.randn(N, DP, generator=g), "cloud": torch.randn(N, O * P * 3, generator=g),
                       "critic": torch.randn(N, DC, generator=g)}, batch_size=[N])


def _alg(value_normalization=True, **kw):
    torch.manual_seed(0)
    obs = _obs(torch.Generator().manual_seed(0))
    actor = PointNetMLPModel(obs, GROUPS, "actor", A, hidden_dims=[32, 32], distribution_cfg=GAUSS)
    critic = PointNetMLPModel(obs, GROUPS, "critic", 1, hidden_dims=[32, 32], value_normalization=value_normalization)
    storage = RolloutStorage("rl", N, T, obs, [A], "cpu")
    return CappedLrPPO(actor, critic, storage, num_mini_batches=2, num_learning_epochs=1, **kw)


def _rollout(alg, reward_mean=300.0, reward_std=80.0, seed=1):
    """Fill the storage with T steps of random observations and large rewards (dense-reward units)."""
    g = torch.Generator().manual_seed(seed)
    with torch.inference_mode():
        for _ in range(T):
            obs = _obs(g)
            alg.act(obs)
            rew = reward_mean + reward_std * torch.randn(N, generator=g)
            alg.process_env_step(obs, rew, torch.zeros(N, dtype=torch.bool), {})
        alg.compute_returns(_obs(g))


def test_value_targets_seen_by_the_critic_have_unit_variance():
    alg = _alg()
    _rollout(alg)
    raw = alg.storage.returns.clone()
    assert raw.std() > 50                                   # returns in reward units: hundreds
    seen = {}
    original = alg.critic.forward

    def spy(*a, **k):                                       # what the value loss compares: normalised outputs
        seen["normalized"] = alg.critic.output_normalized
        return original(*a, **k)

    alg.critic.forward = spy
    losses = alg.update()
    targets = alg.storage.returns                           # rewritten in normalised units by update()
    assert seen["normalized"] and not alg.critic.output_normalized
    assert abs(float(targets.mean())) < 0.05 and abs(float(targets.std()) - 1.0) < 0.05
    norm = alg.critic.value_normalizer
    torch.testing.assert_close(norm.mean, raw.reshape(-1, 1).mean(0), rtol=1e-4, atol=1e-3)
    assert losses["value_std"] == pytest.approx(float(raw.std(unbiased=False)), rel=1e-3)
    # de-normalised outputs for acting and GAE: reward units again
    obs = _obs(torch.Generator().manual_seed(5))
    with torch.no_grad():
        v = alg.critic(obs)
        alg.critic.output_normalized = True
        vn = alg.critic(obs)
        alg.critic.output_normalized = False
    torch.testing.assert_close(v, norm.inverse(vn))


def test_without_value_normalisation_the_value_loss_is_in_reward_units():
    alg = _alg(value_normalization=False)
    _rollout(alg)
    assert alg.update()["value"] > 1000.0          # (hundreds)^2: the clipped critic cannot catch up
    alg = _alg()
    _rollout(alg)
    assert alg.update()["value"] < 10.0


def test_bounds_loss_pushes_means_back_into_the_box_and_only_there():
    alg = _alg(bounds_loss_coef=1.0)
    last = [m for m in alg.actor.mlp if isinstance(m, torch.nn.Linear)][-1]
    obs = _obs(torch.Generator().manual_seed(3))
    for bias, expect_grad in ((3.0, True), (0.0, False)):
        with torch.no_grad():
            last.weight.mul_(0.01)
            last.bias.fill_(bias)
        alg.actor(obs, stochastic_output=True)
        mu = alg.actor.output_mean.detach()
        alg._in_update = True
        try:
            alg.optimizer.zero_grad()
        finally:
            alg._in_update = False
        if expect_grad:   # d/db of mean_n sum_i relu(mu - 1.1)^2 = 2 * mean_n (mu - 1.1)
            torch.testing.assert_close(last.bias.grad, 2 * (mu - ACTION_SOFT_BOUND).mean(0), rtol=1e-4, atol=1e-6)
            assert alg._extra_stats["bounds"][-1] > 0
        else:
            assert last.bias.grad is None or float(last.bias.grad.abs().max()) == 0.0
        alg.optimizer.zero_grad()
        assert all(p.grad is None for p in alg.actor.parameters())   # outside update(): plain zero_grad


def test_the_critic_learns_normalised_values_by_default():
    # (the presets' reward scales are checked where every preset is composed: tests/test_sweep.py)
    assert to_dict(compose("run", []))["agent"]["critic"]["value_normalization"] is True


def test_weights_x100_with_scale_over_100_leave_one_ppo_update_the_same(tmp_path):
    run = ["reward=dense", "num_envs=4", "episode_length=20", "agent.num_steps_per_env=4", "agent.minibatch_size=8",
           "agent.max_iterations=1", "agent.algorithm.num_learning_epochs=2", "agent.actor.hidden_dims=[32,32]",
           "agent.critic.hidden_dims=[32,32]", "eval.steps=0", "device=cpu", "seed=3"]
    base = to_dict(compose("run", run))
    x100 = to_dict(compose("run", run))
    x100["reward"]["scale"] = base["reward"]["scale"] / 100
    for group in ("terms", "task_terms"):
        for term in x100["reward"][group].values():
            term["weight"] = term["weight"] * 100
    a = train(base, run_dir=tmp_path / "a").curves[0]
    b = train(x100, run_dir=tmp_path / "b").curves[0]
    for k in ("value", "surrogate", "value_std"):
        assert a["loss"][k] == pytest.approx(b["loss"][k], rel=1e-4, abs=1e-7), k
    assert a["loss"]["value_std"] > 0
