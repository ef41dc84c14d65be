"""Stage 3 end to end on CPU: presets, 2-iteration PPO runs, resume, run.mcap, bad inputs.

Small everywhere: 4 worlds, 4 steps per env, a 2-epoch tiny Π_h on the session's small synthetic
human_motion artifact (tests/conftest.py), episodes of 20 steps. One env build is ~10 s here.
"""

from __future__ import annotations

import pytest
import torch

from runners.train import train
from trackrl_core.artifacts import Artifact
from trackrl_core.errors import ConfigError, TrackrlError
from trackrl_core.stage import compose, to_dict

torch.set_num_threads(1)
SMALL_PREDICTOR = ["predictor=tiny", "predictor.model.context=4", "predictor.model.hidden=32",
                   "predictor.model.pointnet=[16,32]", "predictor.train.window=16",
                   "predictor.train.batch_size=8", "predictor.train.warmup_steps=10", "predictor.train.epochs=2",
                   "predictor.eval.stride=6", "predictor.eval.horizons=[2,5]",
                   "predictor.eval.guidance.horizons=[5]", "predictor.eval.guidance.hold_steps=5"]
SMALL_RUN = ["num_envs=4", "episode_length=20", "agent.num_steps_per_env=4", "agent.minibatch_size=16",
             "agent.save_interval=1", "agent.algorithm.num_learning_epochs=2", "agent.actor.hidden_dims=[32,32]",
             "agent.critic.hidden_dims=[32,32]", "eval.steps=3", "device=cpu"]


@pytest.fixture(scope="module")
def overrides(human_motion_overrides):
    return human_motion_overrides + SMALL_PREDICTOR + SMALL_RUN


def cfg(overrides, *extra):
    return compose("run", list(overrides) + list(extra))


# Every world ends its episode on the last step of each iteration (no random initial phases): a run
# checkpointed there and resumed continues exactly as the uninterrupted run (TrackEnv.resume_state)
ALIGNED = ["episode_length=4", "agent.init_at_random_ep_len=false"]


@pytest.fixture(scope="module")
def straight(overrides, tmp_path_factory):
    """reward=ours, 4 iterations in one go (also the reference of the resume test)."""
    return train(cfg(overrides, "agent.max_iterations=4", *ALIGNED), run_dir=tmp_path_factory.mktemp("straight"))


def test_presets_compose():
    ours, dense, task = (to_dict(compose("run", [f"reward={r}"]))["reward"] for r in ("ours", "dense", "task"))
    assert set(ours["terms"]) == {"track", "energy_arm", "energy_hand"}
    assert ours["terms"]["track"] == {"func": "envs.rewards:track", "weight": 100.0,
                                      "params": {"command": "pi_h", "norm": "l2sq"}}
    assert ours["commands"] == {"pi_h": {"artifact": None, "dtype": "auto"}} and ours["task_weight"] == 1.0
    assert ours["task_terms"] == task["task_terms"] and set(task["task_terms"]) == {"goal_progress", "near_goal"}
    assert "track" not in dense["terms"] and set(dense["task_terms"]) >= {"fingertip_delta", "lift"}
    assert "commands" not in dense and "commands" not in task   # only ours needs Π_h
    # the run config holds the env's config (conf/env.yaml) as it is, reward=ours and device=auto aside
    env, run = to_dict(compose("env", ["reward=ours"])), to_dict(compose("run"))
    assert all(run[k] == env[k] for k in env if k != "device") and run["device"] == "auto"
    demo = to_dict(compose("run", ["scale=demo"]))
    assert demo["predictor"]["model"]["layers"] == 2 and demo["num_envs"] == 16
    assert to_dict(compose("run", ["robot=allegro"]))["agent"]["algorithm"]["max_learning_rate"] == 5e-3


def test_stage_groups_match_predictor_train_so_cache_keys_match():
    for extra in ([], ["predictor=tiny"], ["source.generator.seed=5"]):
        run, p2 = to_dict(compose("run", extra)), to_dict(compose("predictor_train", extra))
        assert all(run[k] == p2[k] for k in ("source", "preprocess", "predictor", "artifacts_dir"))
    assert to_dict(compose("run", ["scale=demo"]))["predictor"] == to_dict(compose("predictor_train", ["predictor=tiny"]))["predictor"]


def test_unknown_reward_preset_is_a_clear_hydra_error():
    from hydra.errors import MissingConfigException

    with pytest.raises(MissingConfigException, match="reward"):
        compose("run", ["reward=nope"])


def test_ours_run_writes_logs_checkpoints_and_run_mcap(straight, human_motion_artifact):
    run = straight
    assert run.iterations == 4 and [r["iteration"] for r in run.curves] == [0, 1, 2, 3]
    assert sorted(p.name for p in run.run_dir.glob("model_*.pt")) == [f"model_{i}.pt" for i in range(4)]
    assert list(run.run_dir.glob("events.out.tfevents.*"))
    art = Artifact(run.artifact, stage="run", schema_version=1)
    assert set(art.meta.upstream) == {"predictor"}
    topics = art.topics()
    assert topics["/train/iteration"] == 4 and topics["/eval/scene"] == 3 and topics["/eval/objects"] == 3
    rows = list(art.messages("/train/iteration"))
    last = rows[-1]
    assert last["agent_steps"] == 4 * 4 * 4 and last["env_steps_per_s"] > 0
    assert "/track/pred_err_mm" in last["log"] and last["log"]["/track/pred_err_mm"] > 0
    # episode keys appear in the iterations where episodes ended (random initial episode phases)
    assert {"Episode_Reward/track", "Episode/success"} <= set().union(*(r["log"] for r in rows))
    assert min(r["log"]["Episode_Reward/track"] for r in rows if "Episode_Reward/track" in r["log"]) < 0
    ev = art.arrays("eval.npz")
    assert ev["fingertips"].shape == (3, 2, 5, 3) and ev["prediction"].shape == (3, 2, 5, 3)
    assert torch.isfinite(torch.as_tensor(ev["prediction"])).all()
    blob = art.torch("actor.pt")
    assert blob["obs_groups"] == ["policy", "cloud"] and "obs_normalizer._mean" in blob["state_dict"]
    assert art.attachment("policy.onnx")[:2] and run.onnx.exists()


@pytest.mark.parametrize("reward", ["dense", "task"])
def test_two_iteration_runs_of_the_other_presets(overrides, reward, tmp_path):
    # episodes of one iteration's 4 steps: the last iteration ends (and logs) an episode in every world
    run = train(cfg(overrides, f"reward={reward}", "agent.max_iterations=2", "eval.steps=0", "episode_length=4"),
                run_dir=tmp_path)
    art = Artifact(run.artifact, stage="run", schema_version=1)
    assert run.iterations == 2 and art.meta.upstream == {}          # no predictor behind these presets
    log = list(art.messages("/train/iteration"))[-1]["log"]
    assert not any(k.startswith("/track") or k == "Episode_Reward/track" for k in log)
    assert ("Episode_Reward/lift" in log) == (reward == "dense")


def test_resume_continues_exactly_as_the_uninterrupted_run(overrides, straight, tmp_path, monkeypatch):
    # a run "killed" after 2 of its 4 iterations = a run configured for 2, then resumed to 4
    half = train(cfg(overrides, "agent.max_iterations=2", "eval.steps=0", *ALIGNED), run_dir=tmp_path)
    lr_at_kill = half.learning_rate
    assert lr_at_kill != pytest.approx(1e-4)                       # the adaptive schedule moved it
    saved = torch.load(tmp_path / "model_1.pt", weights_only=False)["infos"]
    from runners import runner as runner_mod
    restored = {}
    real = runner_mod.restore_rng_states

    def spy(infos, device, env=None):   # the states as restore_rng_states leaves them
        real(infos, device, env)
        restored.update(torch=torch.get_rng_state(), env=env.gen.get_state())
    monkeypatch.setattr(runner_mod, "restore_rng_states", spy)
    resumed = train(compose("run", list(overrides) + ["agent.max_iterations=4", "resume=true", *ALIGNED]),
                    run_dir=tmp_path)
    assert torch.equal(restored["torch"], saved["torch_rng"]) and torch.equal(restored["env"], saved["env_state"]["gen"])
    assert resumed.resumed_from == 1 and resumed.iterations == straight.iterations == 4
    assert [r["iteration"] for r in resumed.curves] == [0, 1, 2, 3]
    assert resumed.learning_rate == pytest.approx(straight.learning_rate, rel=1e-9)
    # the losses of the iterations after the resume, and the weights at the end, are the uninterrupted run's
    for it in (2, 3):
        a, b = straight.curves[it]["loss"], resumed.curves[it]["loss"]
        assert a.keys() == b.keys() and a
        for k in a:
            assert a[k] == pytest.approx(b[k], rel=1e-6, abs=1e-9), (it, k, a[k], b[k])
    for part in ("actor_state_dict", "critic_state_dict"):
        a = torch.load(straight.run_dir / "model_3.pt", weights_only=False)[part]
        b = torch.load(tmp_path / "model_3.pt", weights_only=False)[part]
        assert a.keys() == b.keys()
        for k in a:
            assert torch.allclose(a[k].float(), b[k].float(), rtol=1e-6, atol=1e-7), (part, k)
    assert a["obs_normalizer.count"] == 4 * 4 * 4


def test_rng_states_mapped_to_a_device_are_restored_from_the_cpu():
    # torch.load(map_location=<cuda>) moves the saved CPU byte tensors to the GPU: restoring must not
    # care where they were mapped (a float copy stands in for the move here: same failure, any host)
    from runners.runner import restore_rng_states
    torch.manual_seed(123)
    state = torch.get_rng_state()
    want = torch.rand(3)
    moved = {"torch_rng": state.to(torch.int64)}   # not a ByteTensor, as on another device
    with pytest.raises(TypeError):
        torch.set_rng_state(moved["torch_rng"])
    restore_rng_states(moved, "cpu")
    assert torch.equal(torch.rand(3), want)


def test_time_budget_stops_cleanly_and_resume_finishes_the_run(overrides, tmp_path):
    # agent.max_minutes=0: out of time after the first iteration -> checkpoint, eval, run.mcap as usual
    run = train(cfg(overrides, "reward=task", "agent.max_iterations=3", "agent.max_minutes=0"), run_dir=tmp_path)
    assert run.iterations == 1 and [r["iteration"] for r in run.curves] == [0]
    assert sorted(p.name for p in tmp_path.glob("model_*.pt")) == ["model_0.pt"]
    summary = next(Artifact(run.artifact, stage="run", schema_version=1).messages("/run/summary"))
    assert summary["iterations"] == 1 and summary["stopped_early"] == "agent.max_minutes=0"
    rest = train(cfg(overrides, "reward=task", "agent.max_iterations=3", "resume=true", "eval.steps=0"),
                 run_dir=tmp_path)
    assert rest.iterations == 3 and [r["iteration"] for r in rest.curves] == [0, 1, 2]


def test_resume_true_under_another_reward_names_what_changed(overrides, tmp_path):
    train(cfg(overrides, "reward=task", "agent.max_iterations=1", "eval.steps=0"), run_dir=tmp_path)
    with pytest.raises(TrackrlError, match=r"model_0.pt: checkpoint does not fit this config: it was trained "
                                           r"with a config that differs in .*reward\."):
        train(cfg(overrides, "reward=ours", "agent.max_iterations=2", "resume=true", "eval.steps=0"), run_dir=tmp_path)


def test_resume_without_checkpoint_is_refused(overrides, tmp_path):
    with pytest.raises(ConfigError, match="no checkpoint"):
        train(cfg(overrides, "resume=true"), run_dir=tmp_path / "empty")


def test_nan_policy_output_stops_with_a_clear_error(overrides, tmp_path, monkeypatch):
    # a NaN in the config is refused before any work, naming the key
    bad_std = cfg(overrides, "reward=task", "agent.max_iterations=1", "agent.actor.distribution_cfg.init_std=nan")
    with pytest.raises(ConfigError, match="agent.actor.distribution_cfg.init_std=nan"):
        train(bad_std, run_dir=tmp_path / "std")
    # a std parameter gone NaN in training: torch refuses to sample; reported as diverged parameters
    from runners.runner import TrackrlRunner

    real_learn = TrackrlRunner.learn

    def diverged_learn(self, *a, **k):
        with torch.no_grad():
            stds = [p for n, p in self.alg.get_policy().named_parameters() if "std" in n]
            assert stds
            for p in stds:
                p.fill_(float("nan"))
        return real_learn(self, *a, **k)

    with monkeypatch.context() as m:
        m.setattr(TrackrlRunner, "learn", diverged_learn)
        with pytest.raises(TrackrlError, match="non-finite"):
            train(cfg(overrides, "reward=task", "agent.max_iterations=1"), run_dir=tmp_path / "std_nan")
    # a NaN action mean (diverged weights): rsl-rl samples NaN actions; stopped before the env sees them
    from runners.models import PointNetMLPModel

    real = PointNetMLPModel.get_latent
    monkeypatch.setattr(PointNetMLPModel, "get_latent", lambda self, *a, **k: real(self, *a, **k) * float("nan"))
    with pytest.raises(TrackrlError, match="NaN/inf actions"):
        train(cfg(overrides, "reward=task", "agent.max_iterations=1"), run_dir=tmp_path / "mean")
