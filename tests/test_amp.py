"""AMP baseline (runners/amp.py): LSGAN loss/reward on hand-made batches, windows, and a 2-iteration run."""

from __future__ import annotations

import copy
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from runners.amp import (AdversarialReward, HumanWindows, discriminator_loss, make_discriminator,
                         relative_windows, style_reward)
from trackrl.core.errors import ConfigError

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
    with pytest.raises(ConfigError, match="window=12: longer than every"):
        HumanWindows(m["fingertips"], m["seq_start"], 12, torch.ones(5, dtype=torch.bool), "cpu", "reward.terms.amp.params")


def test_term_keeps_and_resets_per_world_windows():
    env = SimpleNamespace(keypoints=torch.zeros(2, 5, 3), keypoint_rewarded=torch.tensor([1, 1, 1, 0, 1], dtype=torch.bool),
                          device="cpu", num_envs=2)
    term = AdversarialReward(env, window=3, hidden=(16,), motion=_motion([10, 10]), batch_size=4)
    for step in range(1, 4):
        env.keypoints = torch.full((2, 5, 3), 0.1 * step)
        r = term(env)
        assert r.shape == (2,) and torch.all((r >= 0) & (r <= 1))
    assert term.buf.shape == (2, 3, 4, 3)   # 4 rewarded slots
    assert torch.allclose(term.buf[1, :, 0, 0], torch.tensor([0.1, 0.2, 0.3]))
    env.keypoints = torch.full((2, 5, 3), 0.7)
    term.reset(torch.tensor([0]))
    assert torch.allclose(term.buf[0], torch.full((3, 4, 3), 0.7)) and torch.allclose(term.buf[1, :, 0, 0], torch.tensor([0.1, 0.2, 0.3]))
    # the critic sees the window's older steps relative to the newest: what the next style reward reads
    state = term.critic_state()
    assert state.shape == (2, 1 * 4 * 3) and torch.allclose(state[1], torch.full((12,), -0.1))
    assert torch.count_nonzero(state[0]) == 0
    stats = term.update()                     # trains D on the 3 recorded steps x 2 worlds
    assert {"amp_disc", "amp_gp", "amp_d_human", "amp_d_policy"} <= set(stats) and term.replay_count == 6
    assert term.rollout == []


@pytest.fixture(scope="module")
def amp_run(human_motion_overrides, human_motion_artifact, tmp_path_factory):
    from runners.train import train
    from trackrl.core.stage import compose

    # episodes of one iteration's 4 steps: every iteration ends (and logs) an episode in every world
    cfg = compose("run", human_motion_overrides + ["scale=smoke", "reward=amp", "episode_length=4"])
    return train(cfg, run_dir=tmp_path_factory.mktemp("amp_run"))


def test_amp_run_trains_the_discriminator_each_iteration(amp_run, human_motion_artifact):
    from trackrl.core.artifacts import Artifact

    assert [set(r["loss"]) >= {"amp_disc", "amp_gp", "surrogate"} for r in amp_run.curves] == [True, True]
    assert "Episode_Reward/amp" in amp_run.curves[-1]["log"]
    art = Artifact(amp_run.artifact, stage="run", schema_version=1)
    assert art.meta.upstream == {"human_motion": human_motion_artifact.digest}
    assert art.meta.config["reward"]["method"] == "amp"
    ckpt = torch.load(amp_run.run_dir / "model_1.pt", weights_only=False)
    assert len(ckpt["amp_state_dicts"]) == 1 and "disc" in ckpt["amp_state_dicts"][0]


def test_amp_dense_preset_uses_dense_terms():
    from trackrl.core.stage import compose, to_dict

    c = to_dict(compose("run", ["reward=amp_dense"]))
    assert c["reward"]["method"] == "amp_dense" and c["reward"]["task_terms"] == c["task"]["dense_terms"]
    assert c["reward"]["algorithm"]["class_name"] == "runners.amp:AMPPPO"
    assert c["reward"]["terms"]["amp"]["params"]["gp"] == 10.0


def test_checkpoint_round_trip_restores_the_discriminator(human_motion_overrides, human_motion_artifact, tmp_path):
    from runners.amp import AMPPPO
    from runners.runner import InstrumentedEnv, TrackrlRunner, train_cfg_from
    from runners.train import build_env, env_reward_cfg
    from trackrl.core.stage import compose, to_dict

    c = to_dict(compose("run", human_motion_overrides + ["scale=smoke", "reward=amp"]))
    env = build_env(c, env_reward_cfg(c["reward"]), "cpu")
    agent = {**c["agent"], "algorithm": {**c["agent"]["algorithm"], **c["reward"]["algorithm"]}}
    runner = TrackrlRunner(InstrumentedEnv(env), train_cfg_from(agent, env.num_envs), log_dir=str(tmp_path), device="cpu")
    alg = runner.alg
    assert isinstance(alg, AMPPPO) and len(alg.terms) == 1
    saved = copy.deepcopy(alg.save())     # state_dict() holds references: copy, as torch.save would
    disc = alg.terms[0].disc
    ref = {k: v.clone() for k, v in disc.state_dict().items()}
    with torch.no_grad():
        for p in disc.parameters():
            p.add_(1.0)
    alg.load(saved, None, True)
    assert all(torch.equal(ref[k], v) for k, v in disc.state_dict().items())


def test_amp_algorithm_without_an_adversarial_term_is_a_config_error(human_motion_overrides, human_motion_artifact, tmp_path):
    from runners.runner import InstrumentedEnv, TrackrlRunner, train_cfg_from
    from runners.train import build_env, env_reward_cfg
    from trackrl.core.stage import compose, to_dict

    c = to_dict(compose("run", human_motion_overrides + ["scale=smoke", "reward=task"]))
    env = build_env(c, env_reward_cfg(c["reward"]), "cpu")
    agent = {**c["agent"], "algorithm": {**c["agent"]["algorithm"], "class_name": "runners.amp:AMPPPO"}}
    with pytest.raises(ConfigError, match="no runners.amp:AdversarialReward term"):
        TrackrlRunner(InstrumentedEnv(env), train_cfg_from(agent, env.num_envs), log_dir=str(tmp_path), device="cpu")


def _rank(rank: int, world: int, port: int, out) -> None:
    import torch.distributed as dist

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world)
    env = SimpleNamespace(keypoints=torch.zeros(3, 5, 3), keypoint_rewarded=torch.ones(5, dtype=torch.bool),
                          device="cpu", num_envs=3)
    term = AdversarialReward(env, window=2, hidden=(8,), motion=_motion([10, 10]), batch_size=4, seed=3)
    g = torch.Generator().manual_seed(100 + rank)        # every rank sees other rollouts
    for _ in range(4):
        env.keypoints = torch.rand(3, 5, 3, generator=g)
        term(env)
    term.update()
    # numpy, not tensors: torch shares tensors through file descriptors that vanish when this process exits
    out.put((rank, [p.detach().cpu().numpy().copy() for p in term.disc.parameters()]))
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
