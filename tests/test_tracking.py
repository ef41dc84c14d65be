"""The tracking term r_track on a hand-made env state (a plain function of env attributes)."""

from __future__ import annotations

import copy

import pytest
import torch

from trackrl.core.errors import ArtifactError, ConfigError, TrackrlError
from trackrl.predictor.model import build_model
from runners.tracking import TrackingReward, tracking_error

torch.set_num_threads(1)
N, O, P = 3, 2, 8
TINY = {"context": 4, "layers": 2, "heads": 2, "hidden": 16, "pointnet": [8, 16], "max_objects": 2,
        "num_points": P, "vocab": 22}


class StateEnv:
    """Exactly the attributes the term reads, plus a reset that writes the new state first."""

    def __init__(self, n=N, rewarded=(True, True, True, False, True)):
        g = torch.Generator().manual_seed(0)
        self.num_envs, self.device = n, "cpu"
        self.keypoints = torch.randn(n, 5, 3, generator=g) * 0.1
        self.keypoint_rewarded = torch.tensor(rewarded)
        self.object_clouds = torch.randn(n, O, P, 3, generator=g) * 0.05
        self.object_mask = torch.tensor([[True, False]] * n)
        self.goal_label = torch.arange(1, n + 1)
        self.terms = []
        self.g = g

    def move(self):
        self.keypoints = self.keypoints + 0.01 * torch.randn(self.keypoints.shape, generator=self.g)
        self.object_clouds = self.object_clouds + 0.001 * torch.randn(self.object_clouds.shape, generator=self.g)

    def reset(self, ids):  # like TrackEnv._reset: new state first, then the reward manager's term.reset
        self.keypoints[ids] = torch.randn(len(ids), 5, 3, generator=self.g) * 0.1
        for term in self.terms:
            term.reset(torch.as_tensor(ids))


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
    env = StateEnv()
    term = TrackingReward(env, predictor=build_model(TINY), norm="l2sq", scale=2.0)
    env.terms.append(term)
    rewarded = env.keypoint_rewarded
    for step in range(5):
        before = env.keypoints.clone()
        if step == 3:
            env.reset([1])                     # world 1 ends its episode: new state written, callback runs
            before[1] = env.keypoints[1]
        env.move()
        r = term(env)
        expected = -2.0 * ((before - env.keypoints)[:, rewarded] ** 2).sum(dim=(1, 2))
        torch.testing.assert_close(r, expected, atol=1e-6, rtol=1e-5)
        assert set(term.log) == {"/track/r_track", "/track/pred_err_mm"}
        err_mm = ((before - env.keypoints)[:, rewarded].norm(dim=-1).mean() * 1000)
        assert term.log["/track/pred_err_mm"].item() == pytest.approx(err_mm.item(), rel=1e-4)


def test_history_restarts_at_reset_random_predictor():
    # With random weights the prediction depends on the whole history: after world 0 resets, the term's
    # prediction must equal the batched model run on the post-reset history only (reset state first).
    torch.manual_seed(1)
    model = build_model(TINY)
    for p in model.parameters():
        p.data.normal_(0, 0.2)
    env = StateEnv(n=2)
    term = TrackingReward(env, predictor=model, norm="l1mean")
    env.terms.append(term)
    inputs = {0: [], 1: []}   # per world: the (keypoints, clouds) tokens fed since its reset

    def token(w):
        return env.keypoints[w].clone(), env.object_clouds[w].clone()

    for w in (0, 1):
        inputs[w].append(token(w))
    for step in range(6):
        if step == 2:
            env.reset([0])
            inputs[0] = [token(0)]
        env.move()
        term(env)
        for w in (0, 1):
            kp = torch.stack([k for k, _ in inputs[w]])[None]
            cl = torch.stack([c for _, c in inputs[w]])[None]
            ref = model(kp, cl, env.object_mask[w:w + 1, None].expand(1, kp.shape[1], O), env.goal_label[w:w + 1])[0, -1]
            torch.testing.assert_close(term.prediction[w], ref, atol=1e-4, rtol=1e-4)
            inputs[w].append(token(w))
    assert len(inputs[0]) == 5 and len(inputs[1]) == 7


def test_predictor_for_another_vocabulary_or_cloud_size_is_refused():
    env = StateEnv()
    with pytest.raises(ArtifactError, match="vocabulary"):
        TrackingReward(env, predictor=build_model({**TINY, "vocab": 10}))
    with pytest.raises(ArtifactError, match="points per object"):
        TrackingReward(env, predictor=build_model({**TINY, "num_points": P * 2}))
    with pytest.raises(ArtifactError, match="at most"):
        TrackingReward(env, predictor=build_model({**TINY, "max_objects": 1}))
    with pytest.raises(ConfigError, match="norm"):
        TrackingReward(env, predictor=build_model(TINY), norm="l3")


def test_compute_dtype_auto_is_float32_on_cpu_and_bf16_stays_close():
    env = StateEnv()
    assert TrackingReward(env, predictor=build_model(TINY)).inc.dtype == torch.float32   # auto on CPU
    with pytest.raises(ConfigError, match="dtype"):
        TrackingReward(env, predictor=build_model(TINY), dtype="int8")
    torch.manual_seed(0)
    model = build_model(TINY)
    for p in model.parameters():  # random weights: the output head starts at zero (prediction = input)
        p.data.normal_(0, 0.2)
    f32 = TrackingReward(env, predictor=model, dtype="float32")
    b16 = TrackingReward(env, predictor=copy.deepcopy(model), dtype="bfloat16")  # casts its own copy
    assert b16.inc.dtype == torch.bfloat16
    diff = (f32._predict() - b16._predict()).abs().max().item()
    assert 0 < diff < 5e-3, diff   # bf16 rounds (a difference exists) but stays within millimetres


def test_prefetch_and_cuda_graph_options_give_the_same_rewards_on_cpu():
    # prefetch (before the physics; on CPU computed at once) and cuda_graph (CPU: the eager fallback)
    # change when/how Π_h runs, never what it predicts: same rewards as the plain term, resets included
    torch.manual_seed(2)
    model = build_model(TINY)
    for p in model.parameters():
        p.data.normal_(0, 0.2)
    plain_env, fast_env = StateEnv(), StateEnv()
    plain = TrackingReward(plain_env, predictor=model)
    fast = TrackingReward(fast_env, predictor=copy.deepcopy(model), prefetch=True, cuda_graph=True)
    assert not fast.inc.graphed and not fast.inc.cuda_graph     # no CUDA here: eager fallback
    plain_env.terms.append(plain)
    fast_env.terms.append(fast)
    for step in range(7):
        fast.prefetch()                # what InstrumentedEnv.step does before env.step
        for env in (plain_env, fast_env):
            env.move()
        torch.testing.assert_close(fast(fast_env), plain(plain_env), atol=0, rtol=0)
        if step in (2, 4):
            for env in (plain_env, fast_env):
                env.reset([step % 3])
    # a pending prediction is spent on a full reset (a cleared history), refused on a partial one
    fast.prefetch()
    with pytest.raises(TrackrlError, match="prefetched"):
        fast_env.reset([1])
    fast.prefetch()
    fast.reset(torch.arange(N))
    assert fast._pending is None
