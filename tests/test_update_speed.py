"""The PPO update's speed options (conf/speed, runners/speed.py) on a small real stage-3 setup: one
rollout of the eager runner, then every variant's runner (same seed: the same initial networks) runs
rsl-rl's update on that same batch; its losses and updated weights are compared with the eager ones."""

from __future__ import annotations

from itertools import chain

import pytest
import torch
from tensordict import TensorDict

from runners.distributed import RankInfo
from runners.models import PointNetMLPModel
from runners.runner import TrackrlRunner, train_cfg_from
from runners.speed import apply_speed
from runners.stage3 import build_stage3
from runners.train import train
from trackrl_core.errors import ConfigError
from trackrl_core.stage import compose, to_dict

torch.set_num_threads(1)
T = 4
RUN = ["reward=dense", "num_envs=4", "episode_length=20", f"agent.num_steps_per_env={T}", "agent.minibatch_size=8",
       "agent.algorithm.num_learning_epochs=2", "agent.actor.hidden_dims=[32,32]", "agent.critic.hidden_dims=[32,32]",
       "agent.actor.pointnet_dims=[16,16]", "agent.critic.pointnet_dims=[16,16]",
       "agent.algorithm.bounds_loss_coef=1e-4", "eval.steps=0", "device=cpu", "seed=3"]
STORED = ("actions", "rewards", "dones", "values", "actions_log_prob", "returns", "advantages")


@pytest.fixture(scope="module")
def stage3(tmp_path_factory):
    c = to_dict(compose("run", RUN))
    b = build_stage3(c, tmp_path_factory.mktemp("eager"), RankInfo.from_env(), "cpu")
    alg, env = b.runner.alg, b.ienv
    obs = env.get_observations()
    with torch.inference_mode():   # the rollout of rsl-rl's learn(), as it runs it
        for _ in range(T):
            actions = alg.act(obs)
            obs, rewards, dones, extras = env.step(actions)
            alg.process_env_step(obs, rewards, dones, extras)
        alg.compute_returns(obs)
    st = alg.storage
    batch = {k: getattr(st, k).clone() for k in STORED}
    batch["observations"] = st.observations.clone()
    batch["distribution_params"] = tuple(p.clone() for p in st.distribution_params)
    assert float(batch["advantages"].std()) > 0.1   # a batch with something to learn
    return c, b, batch


def update_with(stage3, tmp_path, speed=None, algorithm=None, unshare=False):
    """A fresh runner with these speed options (and algorithm keys) updated once on the stored batch:
    (losses, {parameter name: value after the update})."""
    c, b, batch = stage3
    agent = apply_speed({**b.agent, "algorithm": {**b.agent["algorithm"], **(algorithm or {})}},
                        {**c["speed"], **(speed or {})})
    cfg = train_cfg_from(agent, b.env.num_envs)
    cfg["check_for_nan"] = False
    torch.manual_seed(0)   # the same initial weights in every variant
    runner = TrackrlRunner(b.ienv, cfg, log_dir=str(tmp_path), device="cpu", writer=False)
    alg = runner.alg
    if unshare:   # the shared encoder without the shared encoding: the critic encodes the cloud again
        alg._raw_actor._encoded = alg._raw_critic._encoded = None
    st = alg.storage
    for k in STORED:
        getattr(st, k).copy_(batch[k])
    st.observations.copy_(batch["observations"])
    st.distribution_params = tuple(p.clone() for p in batch["distribution_params"])
    st.step = T
    torch.manual_seed(1)   # the same minibatch permutation
    losses = alg.update()
    named = chain(alg._raw_actor.named_parameters(prefix="actor"), alg._raw_critic.named_parameters(prefix="critic"))
    return losses, {n: p.detach().clone() for n, p in named}, alg


@pytest.fixture(scope="module")
def eager(stage3, tmp_path_factory):
    return update_with(stage3, tmp_path_factory.mktemp("ref"))


def assert_close(a, b, rel, what):
    (la, pa, _), (lb, pb, _) = a, b
    assert set(la) == set(lb) and len(la) >= 4, (la, lb)   # value, surrogate, entropy, bounds, value_std
    for k in la:
        assert lb[k] == pytest.approx(la[k], rel=rel, abs=rel * 1e-2), (what, k, la[k], lb[k])
    assert pa.keys() == pb.keys()
    for n in pa:
        torch.testing.assert_close(pb[n], pa[n], rtol=rel, atol=rel * 1e-2, msg=f"{what}: {n}")


def test_the_eager_update_is_reproducible_and_moves_the_weights(stage3, eager, tmp_path):
    again = update_with(stage3, tmp_path)
    assert again[0] == eager[0] and all(torch.equal(again[1][n], p) for n, p in eager[1].items())
    torch.manual_seed(0)
    fresh = update_with(stage3, tmp_path, algorithm={"num_learning_epochs": 1})[1]
    assert any(not torch.equal(fresh[n], p) for n, p in eager[1].items())   # the comparisons can fail


def test_pool_first_is_the_same_update(stage3, eager, tmp_path):
    fast = update_with(stage3, tmp_path, speed={"pool_first": True})
    assert fast[2]._raw_actor.encoders["cloud"].pool_first
    # the forward (so every loss) is bit-identical; the backward of the activation rounds differently
    # (torch's ELU gradient is computed from its output on one path, its input on the other)
    assert fast[0] == eager[0]
    assert_close(eager, fast, 1e-6, "pool_first")


def test_fused_adam_is_the_same_update_up_to_rounding(stage3, eager, tmp_path):
    fast = update_with(stage3, tmp_path, speed={"fused_adam": True})
    assert fast[2].optimizer.defaults["fused"] is True
    assert_close(eager, fast, 1e-5, "fused_adam")


def test_a_resumed_run_keeps_its_own_fused_choice(stage3, tmp_path):
    plain, fused = update_with(stage3, tmp_path)[2], update_with(stage3, tmp_path, speed={"fused_adam": True})[2]
    saved_plain, saved_fused = plain.save(), fused.save()
    fused.load(saved_plain, None, strict=True)
    plain.load(saved_fused, None, strict=True)
    assert all(g["fused"] is True for g in fused.optimizer.param_groups)
    assert not any(g["fused"] for g in plain.optimizer.param_groups)
    assert fused.optimizer.state_dict()["state"].keys() == saved_plain["optimizer_state_dict"]["state"].keys()


def test_compiled_models_give_the_eager_update(stage3, eager, tmp_path, monkeypatch):
    # inductor's CPU codegen takes minutes here; aot_eager traces the same graphs (dynamo + AOTAutograd
    # through TensorDict, the distribution, the value normaliser) without generating kernels
    real = torch.compile
    monkeypatch.setattr(torch, "compile", lambda model, mode=None, **kw: real(model, backend="aot_eager", **kw))
    fast = update_with(stage3, tmp_path, speed={"compile": "default"})
    assert type(fast[2].actor).__name__ == "OptimizedModule"
    assert_close(eager, fast, 1e-5, "compile")


def test_bf16_autocast_update_is_within_bf16_tolerance(stage3, eager, tmp_path):
    fast = update_with(stage3, tmp_path, algorithm={"use_mixed_precision": True})
    for k in ("value", "surrogate", "entropy", "value_std"):
        assert fast[0][k] == pytest.approx(eager[0][k], rel=3e-2, abs=2e-3), (k, eager[0][k], fast[0][k])
    assert fast[0] != eager[0]   # it did run in bf16


def test_shared_pointnet_encodes_once_and_equals_encoding_twice(stage3, eager, tmp_path):
    shared = update_with(stage3, tmp_path, speed={"share_pointnet": True})
    alg = shared[2]
    assert alg._raw_critic.encoders is alg._raw_actor.encoders
    params = list(alg.optimizer.param_groups[0]["params"])
    assert len({id(p) for p in params}) == len(params)   # each shared parameter stepped once
    assert set(shared[1]) == set(eager[1]) and shared[0] != eager[0]   # a different model
    with torch.inference_mode():   # the rollout's calls (inference tensors) take the shared path too
        alg.act(stage3[2]["observations"][0])
    twice = update_with(stage3, tmp_path, speed={"share_pointnet": True}, unshare=True)
    assert_close(twice, shared, 1e-5, "share_pointnet")


def test_the_critic_reuses_only_the_actors_encoding_of_the_same_unchanged_cloud():
    groups = {"actor": ["policy", "cloud"], "critic": ["policy", "cloud", "critic"]}
    obs = TensorDict({"policy": torch.randn(6, 5), "cloud": torch.randn(6, 2 * 10 * 3), "critic": torch.randn(6, 3)},
                     batch_size=[6])
    actor = PointNetMLPModel(obs, groups, "actor", 2, hidden_dims=[8], num_points=10, pointnet_dims=[8])
    critic = PointNetMLPModel(obs, groups, "critic", 1, hidden_dims=[8], num_points=10, pointnet_dims=[8])
    critic.share_encoders(actor)
    calls = []
    actor.encoders["cloud"].register_forward_hook(lambda *a: calls.append(1))

    def fresh(o):   # the critic with the shared encoder evaluated anew
        cache, critic._encoded = critic._encoded, None
        try:
            return critic(o)
        finally:
            critic._encoded = cache

    with torch.inference_mode():   # the rollout: PPO.act
        actor(obs)
        v = critic(obs)
        assert len(calls) == 1 and torch.equal(v, fresh(obs))
        critic(obs)                # read once: compute_returns' own call encodes
        assert len(calls) == 3
    obs = obs.clone()
    actor(obs)
    obs["cloud"].add_(0.5)         # changed in place after the actor's call
    assert torch.equal(critic(obs), fresh(obs)) and len(calls) == 6   # + the fresh one
    actor(obs)
    with torch.no_grad():          # an optimiser step in between
        next(actor.encoders.parameters()).add_(0.1)
    assert torch.equal(critic(obs), fresh(obs)) and len(calls) == 9
    actor(obs)
    with torch.no_grad():          # another grad mode than the actor's
        critic(obs)
    assert len(calls) == 11


def test_speed_options_are_refused_with_one_line(tmp_path, monkeypatch):
    base = ["reward=dense", "num_envs=2", "agent.num_steps_per_env=2", "agent.max_iterations=1", "eval.steps=0",
            "device=cpu"]
    with pytest.raises(ConfigError, match=r"speed.compile.*one of auto, default, max-autotune-no-cudagraphs"):
        train(compose("run", base + ["speed.compile=reduce-overhead"]), run_dir=tmp_path / "a")

    with pytest.raises(ConfigError, match=r"^speed.compile=default with agent.algorithm.use_mixed_precision=true "
                                          r"needs speed.pool_first=true \(inductor gives NaN"):
        train(compose("run", base + ["speed.compile=default", "++agent.algorithm.use_mixed_precision=true"]),
              run_dir=tmp_path / "bf16")

    def no_compiler(*a, **k):
        raise RuntimeError("InductorError: no working C++ compiler found\ndetails")

    monkeypatch.setattr(torch, "compile", no_compiler)
    with pytest.raises(ConfigError, match=r"^speed.compile=default: torch.compile is unavailable on cpu "
                                          r"\(RuntimeError: InductorError: no working C\+\+ compiler found\)$"):
        train(compose("run", base + ["speed.compile=default"]), run_dir=tmp_path / "b")
    with pytest.raises(ConfigError, match=r"pool_first needs a non-decreasing activation"):
        train(compose("run", base + ["speed.pool_first=true", "agent.actor.activation=gelu"]), run_dir=tmp_path / "c")


def test_speed_options_do_not_keep_a_checkpoint_from_resuming():
    from runners.resume import comparable

    c = to_dict(compose("run", RUN))
    fast = to_dict(compose("run", RUN + ["speed.fused_adam=true", "speed.compile=default", "speed.pool_first=true"]))
    old = {**c, "speed": {k: c["speed"][k] for k in ("per_step_checks", "pi_h_graph", "pi_h_prefetch")}}
    assert comparable(fast) == comparable(c) == comparable(old)
    assert comparable(to_dict(compose("run", RUN + ["speed.share_pointnet=true"]))) != comparable(c)


def test_auto_turns_the_update_options_on_for_cuda_only():
    c = to_dict(compose("run", RUN))
    assert {c["speed"][k] for k in ("fused_adam", "compile", "pool_first")} == {"auto"}   # the defaults
    agent = c["agent"]
    assert apply_speed(agent, c["speed"], "cpu") == apply_speed(
        agent, {**c["speed"], "fused_adam": False, "compile": None, "pool_first": False}, "cpu") == agent
    fast = apply_speed(agent, c["speed"], "cuda:0")
    assert fast["algorithm"]["fused_optimizer"] is True and fast["torch_compile_mode"] == "default"
    assert fast["actor"]["pool_first"] is True and fast["critic"]["pool_first"] is True
    # auto keeps off what would change the function or be refused: the pool first of a non-monotone
    # activation, and so the compile of the bf16 update without it
    gelu = {**agent, "actor": {**agent["actor"], "activation": "gelu"},
            "algorithm": {**agent["algorithm"], "use_mixed_precision": True}}
    slow = apply_speed(gelu, c["speed"], "cuda")
    assert "pool_first" not in slow["actor"] and "torch_compile_mode" not in slow
    assert slow["algorithm"]["fused_optimizer"] is True
    assert apply_speed(gelu, {**c["speed"], "pool_first": False, "compile": "default"}, "cuda")["torch_compile_mode"] == "default"
