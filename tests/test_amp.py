"""AMP baseline (runners/amp.py): LSGAN loss/reward on hand-made batches, windows (the env's
fingertip_window history group), the style reward AMPPPO adds, and a 2-iteration run."""

from __future__ import annotations

import copy
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from envs.observations import FingertipWindow
from runners.amp import (HumanWindows, StyleDiscriminator, discriminator_loss, make_discriminator,
                         relative_windows, style_reward)
from trackrl_core.errors import ConfigError

torch.set_num_threads(1)


def test_style_reward_values():
    d = torch.tensor([1.0, -1.0, 0.0, 3.0, -5.0])
    assert torch.allclose(style_reward(d), torch.tensor([1.0, 0.0, 0.75, 0.0, 0.0]))


def test_constant_discriminator_has_zero_gradient_penalty_and_lsgan_value():
    disc = make_discriminator(6, (8,))
    with torch.no_grad():
        disc[-1].weight.zero_()
        disc[-1].bias.fill_(1.0)             # D == 1 everywhere
    loss, stats = discriminator_loss(disc, torch.randn(16, 6), torch.randn(16, 6), gp_weight=10.0)
    assert stats["amp_gp"] == 0.0
    assert stats["amp_disc"] == pytest.approx(4.0)   # (1-1)^2 + (1+1)^2
    assert float(loss.detach()) == pytest.approx(4.0)


def test_discriminator_separates_moving_from_static_windows():
    torch.manual_seed(0)
    w, k = 4, 2
    t = torch.arange(w, dtype=torch.float32)[None, :, None, None]
    human = (0.02 * t * torch.ones(64, w, k, 3)) + 0.1 * torch.randn(64, 1, 1, 3)   # moving, anywhere
    policy = torch.ones(64, w, k, 3) * 0.1 * torch.randn(64, 1, 1, 3)                # static, anywhere
    xh, xp = relative_windows(human, 10.0), relative_windows(policy, 10.0)
    disc = make_discriminator(w * k * 3, (32, 32))
    opt = torch.optim.Adam(disc.parameters(), lr=1e-3)
    for _ in range(200):
        loss, stats = discriminator_loss(disc, xh, xp, gp_weight=0.1)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        assert stats["amp_d_human"] > 0.5 and stats["amp_d_policy"] < -0.5
        assert style_reward(disc(xh)).mean() > 0.8 and style_reward(disc(xp)).mean() < 0.2


def test_relative_windows_ignore_placement():
    win = torch.randn(3, 4, 5, 3)
    assert torch.allclose(relative_windows(win, 10.0), relative_windows(win + torch.tensor([0.3, -0.2, 0.1]), 10.0),
                          atol=1e-5)


def _motion(lengths):
    starts = np.concatenate([[0], np.cumsum(lengths)])
    tips = np.zeros((starts[-1], 5, 3), np.float32)
    for s, (a, b) in enumerate(zip(starts[:-1], starts[1:])):
        tips[a:b] = s + 0.01 * np.arange(b - a)[:, None, None]   # sequence id + frame counter
    return {"fingertips": tips, "seq_start": starts, "seq_split": np.zeros(len(lengths), np.int64)}


def test_human_windows_stay_inside_sequences_and_pad_the_start():
    m = _motion([6, 9, 3])
    hw = HumanWindows(m["fingertips"], m["seq_start"], 4, torch.ones(5, dtype=torch.bool), "cpu", "t")
    assert hw.num_windows == 5 + 8   # windows end at frames 1.. of a sequence; the 3-frame one is skipped
    win = hw.sample(500, torch.Generator().manual_seed(0))[..., 0, 0]   # [n, W]
    assert torch.all(win.floor() == win[:, :1].floor())                  # one sequence per window
    steps = torch.diff(win, dim=1)
    assert torch.all((steps.abs() < 1e-6) | ((steps - 0.01).abs() < 1e-5))   # repeats only as padding
    assert torch.all((steps[:, 1:] >= steps[:, :-1] - 1e-6))                 # padding only at the start
    assert (steps[:, 0].abs() < 1e-6).any() and torch.all(steps[:, -1] > 0)   # padded starts; never all padding


def test_window_longer_than_every_sequence_is_a_config_error():
    m = _motion([6, 9])
    with pytest.raises(ConfigError, match="fingertip_window.steps=12: longer than every"):
        HumanWindows(m["fingertips"], m["seq_start"], 12, torch.ones(5, dtype=torch.bool), "cpu",
                     "reward.observations.fingertip_window.steps")


def _tips_env(n):
    rewarded = torch.tensor([1, 1, 1, 0, 1], dtype=torch.bool)
    return SimpleNamespace(keypoints=torch.zeros(n, 5, 3), keypoint_rewarded=rewarded,
                           keypoint_rewarded_ids=rewarded.nonzero().flatten(), device="cpu", num_envs=n)


def test_env_keeps_and_resets_per_world_windows_and_d_trains_on_them():
    env = _tips_env(2)
    window = FingertipWindow(env, steps=3)
    disc = StyleDiscriminator(env.keypoint_rewarded, 3, "cpu", hidden=(16,), motion=_motion([10, 10]), batch_size=4)
    for step in range(1, 4):
        env.keypoints = torch.full((2, 5, 3), 0.1 * step)
        window.push()
        r = disc.reward(window.observation())
        assert r.shape == (2,) and torch.all((r >= 0) & (r <= 1))
    assert window.buf.shape == (2, 3, 4, 3) and window.observation().shape == (2, 36)   # 4 rewarded slots
    assert torch.allclose(window.buf[1, :, 0, 0], torch.tensor([0.1, 0.2, 0.3]))
    before = window.observation()
    env.keypoints = torch.full((2, 5, 3), 0.7)
    window.reset(torch.tensor([0]))
    assert torch.allclose(window.buf[0], torch.full((3, 4, 3), 0.7)) and torch.allclose(window.buf[1, :, 0, 0], torch.tensor([0.1, 0.2, 0.3]))
    assert torch.allclose(before[0, :12], torch.full((12,), 0.1))   # the window before the reset is kept as it was
    # the critic sees the window's older steps relative to the newest: what the next style reward reads
    state = window.critic_state()
    assert state.shape == (2, 1 * 4 * 3) and torch.allclose(state[1], torch.full((12,), -0.1))
    assert torch.count_nonzero(state[0]) == 0
    stats = disc.update()                     # trains D on the 3 recorded steps x 2 worlds
    assert {"amp_disc", "amp_gp", "amp_d_human", "amp_d_policy"} <= set(stats) and disc.replay_count == 6
    assert disc.rollout == []
    with pytest.raises(ConfigError, match="fingertip_window.steps=1: a window of motion"):
        FingertipWindow(env, steps=1)


@pytest.fixture(scope="module")
def amp_run(human_motion_overrides, human_motion_artifact, tmp_path_factory):
    from runners.train import train
    from trackrl_core.stage import compose

    # episodes of one iteration's 4 steps: every iteration ends (and logs) an episode in every world
    cfg = compose("run", human_motion_overrides + ["scale=smoke", "reward=amp", "episode_length=4"])
    return train(cfg, run_dir=tmp_path_factory.mktemp("amp_run"))


def test_amp_run_trains_the_discriminator_each_iteration(amp_run, human_motion_artifact):
    from trackrl_core.artifacts import Artifact

    assert [set(r["loss"]) >= {"amp_disc", "amp_gp", "surrogate", "amp_style_reward"} for r in amp_run.curves] == [True, True]
    assert all(0 < r["loss"]["amp_style_reward"] <= 0.1 for r in amp_run.curves)   # r_style in [0, 1] x 0.1
    art = Artifact(amp_run.artifact, stage="run", schema_version=1)
    assert art.meta.upstream == {"human_motion": human_motion_artifact.digest}
    assert art.meta.config["reward"]["method"] == "amp"
    ckpt = torch.load(amp_run.run_dir / "model_1.pt", weights_only=False)
    assert "disc" in ckpt["amp_state_dict"] and "optimizer" in ckpt["amp_state_dict"]


def test_amp_dense_preset_uses_dense_terms():
    from trackrl_core.stage import compose, to_dict

    c = to_dict(compose("run", ["reward=amp_dense"]))
    assert c["reward"]["method"] == "amp_dense" and c["reward"]["task_terms"] == c["task"]["dense_terms"]
    assert c["reward"]["algorithm"]["class_name"] == "runners.amp:AMPPPO"
    assert c["reward"]["algorithm"]["amp_cfg"]["gp"] == 10.0 and c["reward"]["observations"]["fingertip_window"]["steps"] == 4
    # r_style weighs 1 x reward.scale in both presets: 0.01 under the dense scale, 0.1 under the sparse one
    assert c["reward"]["algorithm"]["style_weight"] == 0.01
    assert to_dict(compose("run", ["reward=amp"]))["reward"]["algorithm"]["style_weight"] == 0.1
    assert set(c["reward"]["terms"]) == {"energy_arm", "energy_hand"}   # the style reward is no env term


@pytest.fixture(scope="module")
def amp_runner(human_motion_overrides, human_motion_artifact, tmp_path_factory):
    from runners.runner import InstrumentedEnv, TrackrlRunner, train_cfg_from
    from runners.stage3 import agent_config, build_env
    from trackrl_core.stage import compose, to_dict

    c = to_dict(compose("run", human_motion_overrides + ["scale=smoke", "reward=amp", "device=cpu"]))
    env = build_env(c, "cpu")
    runner = TrackrlRunner(InstrumentedEnv(env), train_cfg_from(agent_config(c), env.num_envs),
                           log_dir=str(tmp_path_factory.mktemp("amp_runner")), device="cpu")
    return env, runner


def test_checkpoint_round_trip_restores_the_discriminator(amp_runner):
    from runners.amp import AMPPPO

    alg = amp_runner[1].alg
    assert isinstance(alg, AMPPPO) and alg.style_weight == 0.1
    saved = copy.deepcopy(alg.save())     # state_dict() holds references: copy, as torch.save would
    disc = alg.amp.disc
    ref = {k: v.clone() for k, v in disc.state_dict().items()}
    with torch.no_grad():
        for p in disc.parameters():
            p.add_(1.0)
    alg.load(saved, None, True)
    assert all(torch.equal(ref[k], v) for k, v in disc.state_dict().items())


def test_the_algorithm_adds_the_style_reward_of_the_final_windows(amp_runner):
    # PPO stores the env's reward + style_weight * r_sty of each world's window before the step's
    # resets (extras["final_obs"]), and the env's reward alone in a world reset for a non-finite state
    env, runner = amp_runner
    alg = runner.alg
    with torch.inference_mode():
        obs = env.get_observations()
        alg.act(obs)
        obs, rew, dones, extras = env.step(torch.zeros(env.num_envs, env.num_actions))
        assert not extras["time_outs"].any()              # no bootstrapping in the stored reward
        final = extras["final_obs"]["fingertip_window"]
        extras["nonfinite"] = extras["nonfinite"].clone()
        extras["nonfinite"][0] = True
        x = relative_windows(final.reshape(env.num_envs, 4, 4, 3), 10.0)
        style = 0.1 * style_reward(alg.amp.disc(x).squeeze(-1))
        alg.process_env_step(obs, rew, dones, extras)
    stored = alg.storage.rewards[alg.storage.step - 1].squeeze(-1)
    assert torch.allclose(stored[1:], rew[1:] + style[1:]) and torch.equal(stored[0], rew[0])
    assert torch.all(style[1:] > 0) and torch.equal(alg.added_rewards[1:], style[1:])
    alg.storage.clear()
    alg.amp.rollout.clear()


def test_amp_algorithm_without_the_fingertip_window_is_a_config_error(human_motion_overrides, human_motion_artifact, tmp_path):
    from runners.runner import InstrumentedEnv, TrackrlRunner, train_cfg_from
    from runners.stage3 import agent_config, build_env
    from trackrl_core.stage import compose, to_dict

    c = to_dict(compose("run", human_motion_overrides + ["scale=smoke", "reward=task", "device=cpu"]))
    env = build_env(c, "cpu")
    amp = to_dict(compose("run", human_motion_overrides + ["reward=amp"]))["reward"]["algorithm"]
    agent = agent_config({**c, "reward": {**c["reward"], "algorithm": amp}})
    with pytest.raises(ConfigError, match="the env offers no 'fingertip_window' observation group"):
        TrackrlRunner(InstrumentedEnv(env), train_cfg_from(agent, env.num_envs), log_dir=str(tmp_path), device="cpu")


def _rank(rank: int, world: int, port: int, out) -> None:
    import torch.distributed as dist

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world)
    disc = StyleDiscriminator(torch.ones(5, dtype=torch.bool), 2, "cpu", hidden=(8,), motion=_motion([10, 10]),
                              batch_size=4, seed=3)
    g = torch.Generator().manual_seed(100 + rank)        # every rank sees other rollouts
    for _ in range(4):
        disc.reward(torch.rand(3, 2 * 5 * 3, generator=g))
    disc.update()
    # numpy, not tensors: torch shares tensors through file descriptors that vanish when this process exits
    out.put((rank, [p.detach().cpu().numpy().copy() for p in disc.disc.parameters()]))
    dist.destroy_process_group()


def test_discriminator_stays_identical_across_ranks():
    import socket

    import torch.multiprocessing as mp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    procs = [ctx.Process(target=_rank, args=(r, 2, port, out)) for r in range(2)]
    for p in procs:
        p.start()
    # generous: two spawned interpreters importing torch can take minutes on a loaded 2-core box
    got = dict(out.get(timeout=600) for _ in procs)
    for p in procs:
        p.join(timeout=120)
    assert all(p.exitcode == 0 for p in procs)
    assert all(np.allclose(a, b, atol=1e-6) for a, b in zip(got[0], got[1]))
