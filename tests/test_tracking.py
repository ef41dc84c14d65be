"""Π_h's command (envs/commands.py) and r_track (envs.rewards:track) on a hand-made env state (plain
tensors standing in for the env attributes they read)."""

from __future__ import annotations

import copy
from types import SimpleNamespace

import pytest
import torch

from envs.commands import CommandManager, PredictedKeypoints
from envs.rewards import track, tracking_error
from runners.stage3 import pi_h_command
from trackrl_core.errors import ArtifactError, ConfigError, TrackrlError
from predictor import FusedDecoder, IncrementalPredictor
from predictor.model import build_model

torch.set_num_threads(1)
N, O, P = 3, 2, 8
TINY = {"context": 4, "layers": 2, "heads": 2, "hidden": 16, "pointnet": [8, 16], "max_objects": 2,
        "num_points": P, "vocab": 22}


def random_model(seed: int):
    torch.manual_seed(seed)
    model = build_model(TINY)
    for p in model.parameters():  # random weights: the output head starts at zero (prediction = input)
        p.data.normal_(0, 0.2)
    return model


class StateEnv:
    """Exactly the attributes the command and the reward read, plus a reset that writes the new state
    first and then tells the commands (as TrackEnv._reset)."""

    def __init__(self, model=None, n=N, rewarded=(True, True, True, False, True), **command):
        g = torch.Generator().manual_seed(0)
        self.num_envs, self.device = n, "cpu"
        self.keypoints = torch.randn(n, 5, 3, generator=g) * 0.1
        self.keypoint_rewarded = torch.tensor(rewarded)
        self.keypoint_rewarded_ids = self.keypoint_rewarded.nonzero().flatten()
        self.object_clouds = torch.randn(n, O, P, 3, generator=g) * 0.05
        self.object_mask = torch.tensor([[True, False]] * n)
        self.goal_label = torch.arange(1, n + 1)
        self.g = g
        if model is not None:
            decoder = IncrementalPredictor(model, n, "cpu", num_objects=O, cuda_graph=command.pop("cuda_graph", False))
            self.command_manager = CommandManager(self, {"pi_h": {}}, {
                "pi_h": lambda env: PredictedKeypoints(env, decoder, **command)})
            self.pi_h = self.command_manager.get_term("pi_h")

    def move(self):
        self.keypoints = self.keypoints + 0.01 * torch.randn(self.keypoints.shape, generator=self.g)
        self.object_clouds = self.object_clouds + 0.001 * torch.randn(self.object_clouds.shape, generator=self.g)

    def reset(self, ids):
        self.keypoints[ids] = torch.randn(len(ids), 5, 3, generator=self.g) * 0.1
        self.command_manager.reset(torch.as_tensor(ids))

    def step(self, norm="l2sq"):
        """What TrackEnv.step does around the command: the physics, the reward, then step()."""
        self.move()
        r = track(self, norm=norm)
        self.command_manager.step()
        return r


def counted(decoder):
    calls = []
    step = decoder.step
    decoder.step = lambda *a: calls.append(1) or step(*a)
    return calls


def test_tracking_error_norms_hand_computed():
    pred = torch.zeros(1, 5, 3)
    kp = torch.tensor([[[1.0, 0, 0], [0, 2.0, 0], [0, 0, 0], [5.0, 5.0, 5.0], [0, 0, -1.0]]])
    rewarded = torch.tensor([True, True, True, False, True])
    assert tracking_error(pred, kp, rewarded, "l2sq").item() == pytest.approx(1 + 4 + 0 + 1)
    assert tracking_error(pred, kp, rewarded, "l1mean").item() == pytest.approx((1 + 2 + 1) / 12)
    with pytest.raises(ConfigError, match="norm"):
        tracking_error(pred, kp, rewarded, "l3")


def test_time_indexing_and_reset_with_constant_position_predictor():
    # A fresh delta-output model has a zero head: it predicts k̂_{t+1} = k_t exactly. So r_track of the
    # step t -> t+1 must be -||k_t - k_{t+1}||² (rewarded slots), and after a reset k_t is the RESET state.
    torch.manual_seed(0)
    env = StateEnv(build_model(TINY))
    calls = counted(env.pi_h.decoder)
    rewarded = env.keypoint_rewarded
    for step in range(5):
        before = env.keypoints.clone()
        if step == 3:
            env.reset([1])                     # world 1 ends its episode: new state written, command told
            before[1] = env.keypoints[1]
        if step % 2:                           # the critic's observation asks first on odd steps
            env.pi_h.critic_state()
        r = env.step()
        expected = -((before - env.keypoints)[:, rewarded] ** 2).sum(dim=(1, 2))
        torch.testing.assert_close(r, expected, atol=1e-6, rtol=1e-5)
        assert set(env.pi_h.log) == {"/track/pred_err_mm"}
        err_mm = ((before - env.keypoints)[:, rewarded].norm(dim=-1).mean() * 1000)
        assert env.pi_h.log["/track/pred_err_mm"].item() == pytest.approx(err_mm.item(), rel=1e-4)
        assert len(calls) == step + 1          # one decode per control step, whoever asked first
    env.command_manager.step()                 # a step nobody asked about still feeds its token
    assert len(calls) == 6


def test_history_restarts_at_reset_random_predictor():
    # With random weights the prediction depends on the whole history: after world 0 resets, the
    # command's prediction must equal the batched model run on the post-reset history only.
    model = random_model(1)
    env = StateEnv(model, n=2)
    inputs = {0: [], 1: []}   # per world: the (keypoints, clouds) tokens fed since its reset

    def token(w):
        return env.keypoints[w].clone(), env.object_clouds[w].clone()

    for w in (0, 1):
        inputs[w].append(token(w))
    for step in range(6):
        if step == 2:
            env.reset([0])
            inputs[0] = [token(0)]
        env.step(norm="l1mean")
        for w in (0, 1):
            kp = torch.stack([k for k, _ in inputs[w]])[None]
            cl = torch.stack([c for _, c in inputs[w]])[None]
            ref = model(kp, cl, env.object_mask[w:w + 1, None].expand(1, kp.shape[1], O), env.goal_label[w:w + 1])[0, -1]
            torch.testing.assert_close(env.pi_h.prediction[w], ref, atol=1e-4, rtol=1e-4)
            inputs[w].append(token(w))
    assert len(inputs[0]) == 5 and len(inputs[1]) == 7


def test_predictor_for_another_vocabulary_or_cloud_size_is_refused():
    env = StateEnv()
    make = lambda cfg, n=N: PredictedKeypoints(env, IncrementalPredictor(build_model(cfg), n, "cpu"), source="p.mcap")
    with pytest.raises(ArtifactError, match="p.mcap: predictor label vocabulary"):
        make({**TINY, "vocab": 10})
    with pytest.raises(ArtifactError, match="points per object"):
        make({**TINY, "num_points": P * 2})
    with pytest.raises(ArtifactError, match="at most"):
        make({**TINY, "max_objects": 1})
    with pytest.raises(ConfigError, match="streams 2 worlds"):
        make(TINY, n=2)
    with pytest.raises(ConfigError, match="norm"):
        StateEnv(build_model(TINY)).step(norm="l3")


def test_commands_the_preset_names_must_be_handed_over_and_no_others():
    env = StateEnv()
    with pytest.raises(ConfigError, match="reward.commands.pi_h: the reward preset needs this command"):
        CommandManager(env, {"pi_h": {"artifact": None}}, {})
    with pytest.raises(ConfigError, match="command 'pi_h' was handed over"):
        CommandManager(env, {}, {"pi_h": lambda e: None})
    with pytest.raises(ConfigError, match="no command 'other'"):
        StateEnv(build_model(TINY)).command_manager.get_command("other")


def test_the_assembly_picks_the_compute_dtype_and_bf16_stays_close():
    c = {"reward": {"commands": {"pi_h": {"dtype": "auto"}}}, "profile": False,
         "speed": {"per_step_checks": False, "pi_h_graph": False, "pi_h_prefetch": False}}
    art = SimpleNamespace(path="p.mcap")
    env = StateEnv()
    assert pi_h_command(c, art, build_model(TINY), "cpu")(env).decoder.dtype == torch.float32   # auto on CPU
    c["reward"]["commands"]["pi_h"]["dtype"] = "int8"
    with pytest.raises(ConfigError, match="reward.commands.pi_h.dtype='int8'"):
        pi_h_command(c, art, build_model(TINY), "cpu")
    model = random_model(0)
    f32 = IncrementalPredictor(model, N, "cpu", torch.float32, num_objects=O)
    b16 = IncrementalPredictor(copy.deepcopy(model), N, "cpu", torch.bfloat16, num_objects=O)  # casts its own copy
    args = (env.keypoints, env.object_clouds, env.object_mask, env.goal_label)
    diff = (f32.step(*args) - b16.step(*args)).abs().max().item()
    assert 0 < diff < 5e-3, diff   # bf16 rounds (a difference exists) but stays within millimetres


def test_the_assembly_decodes_with_the_fused_decoder_unless_told_the_ring():
    speed = {"per_step_checks": False, "pi_h_graph": "auto", "pi_h_prefetch": False, "pi_h_decoder": "fused",
             "pi_h_attention": "reduce", "pi_h_compile": None}
    c = {"reward": {"commands": {"pi_h": {"dtype": "auto"}}}, "profile": False, "speed": speed}
    art, env = SimpleNamespace(path="p.mcap"), StateEnv()
    fused = pi_h_command(c, art, build_model(TINY), "cpu")(env).decoder
    assert isinstance(fused, FusedDecoder) and fused.attention == "reduce" and fused.T == O + 1
    assert not fused.cuda_graph   # auto: the graph on CUDA only
    ring = pi_h_command({**c, "speed": {**speed, "pi_h_decoder": "ring"}}, art, build_model(TINY), "cpu")(env).decoder
    assert isinstance(ring, IncrementalPredictor)
    with pytest.raises(ConfigError, match="speed.pi_h_decoder='flash'"):
        pi_h_command({**c, "speed": {**speed, "pi_h_decoder": "flash"}}, art, build_model(TINY), "cpu")


def test_prefetch_and_cuda_graph_options_give_the_same_rewards_on_cpu():
    # prefetch (at the start of env.step; on CPU computed at once) and cuda_graph (CPU: the eager
    # fallback) change when/how Π_h runs, never what it predicts: same rewards, resets included
    model = random_model(2)
    plain_env = StateEnv(model)
    fast_env = StateEnv(copy.deepcopy(model), prefetch=True, cuda_graph=True)
    fast = fast_env.pi_h
    assert not fast.decoder.graphed and not fast.decoder.cuda_graph     # no CUDA here: eager fallback
    for step in range(7):
        fast_env.command_manager.prefetch()     # what TrackEnv.step does first
        torch.testing.assert_close(fast_env.step(), plain_env.step(), atol=0, rtol=0)
        if step in (2, 4):
            for env in (plain_env, fast_env):
                env.reset([step % 3])
    # a pending prediction is spent on a full reset (a cleared history), refused on a partial one
    fast.prefetch()
    with pytest.raises(TrackrlError, match="pending"):
        fast_env.reset([1])
    fast.prefetch()
    fast.reset(torch.arange(N))
    assert fast._pending is None
