"""The CUDA subset (``pytest -m cuda``; skipped on a host without CUDA, so CI's CPU box skips it):
what only a GPU can show — resume with the checkpoint mapped onto the GPU, Π_h decoded in bf16, a
real inductor compile of the PPO update. Π_h's CUDA-graph decode has its test beside the decoder's.

Tolerances are looser than the CPU suite's: mujoco-warp's kernels on CUDA sum contacts with atomics,
so two identical CUDA runs agree to float rounding, not bit for bit."""

from __future__ import annotations

import pytest
import torch

from runners.train import train
from trackrl_core.stage import compose

pytestmark = [pytest.mark.cuda,
              pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")]

SMALL = ["predictor=tiny", "predictor.model.context=4", "predictor.model.hidden=32", "predictor.model.pointnet=[16,32]",
         "predictor.train.window=16", "predictor.train.batch_size=8", "predictor.train.warmup_steps=10",
         "predictor.train.epochs=2", "predictor.eval.stride=6", "predictor.eval.horizons=[2,5]",
         "predictor.eval.guidance.horizons=[5]", "predictor.eval.guidance.hold_steps=5",
         "num_envs=64", "episode_length=4", "agent.init_at_random_ep_len=false", "agent.num_steps_per_env=4",
         "agent.minibatch_size=64", "agent.save_interval=1", "agent.algorithm.num_learning_epochs=2",
         "agent.actor.hidden_dims=[32,32]", "agent.critic.hidden_dims=[32,32]", "eval.steps=0", "device=cuda"]


def test_resume_on_cuda_restores_the_rng_states_and_continues_the_run(human_motion_overrides, tmp_path, monkeypatch):
    # what broke: torch.load(map_location=cuda) moved the saved CPU RNG states onto the GPU
    from runners import runner as runner_mod
    base = human_motion_overrides + SMALL
    straight = train(compose("run", base + ["agent.max_iterations=4"]), run_dir=tmp_path / "straight")
    train(compose("run", base + ["agent.max_iterations=2"]), run_dir=tmp_path / "split")
    saved = torch.load(tmp_path / "split" / "model_1.pt", map_location="cuda", weights_only=False)["infos"]
    assert saved["torch_rng"].is_cuda and saved["cuda_rng"].is_cuda
    restored, real = {}, runner_mod.restore_rng_states

    def spy(infos, device, env=None):
        real(infos, device, env)
        restored.update(torch=torch.get_rng_state(), cuda=torch.cuda.get_rng_state(torch.device(device)),
                        env=env.gen.get_state())
    monkeypatch.setattr(runner_mod, "restore_rng_states", spy)
    resumed = train(compose("run", base + ["agent.max_iterations=4", "resume=true"]), run_dir=tmp_path / "split")
    for k, saved_k in (("torch", "torch_rng"), ("cuda", "cuda_rng")):
        assert torch.equal(restored[k], saved[saved_k].cpu()), k
    assert torch.equal(restored["env"], saved["env_state"]["gen"].cpu())
    assert resumed.resumed_from == 1 and [r["iteration"] for r in resumed.curves] == [0, 1, 2, 3]
    # Two uninterrupted CUDA runs of this config differ by up to 5 % in the value loss of iteration 3
    # (H100, 2026-12-21: 0.4040 against 0.4257; mujoco-warp's contact atomics): the resumed run is
    # held to that envelope, not to the CPU suite's 1e-6 (tests/test_run.py)
    for it in (2, 3):
        a, b = straight.curves[it]["loss"], resumed.curves[it]["loss"]
        print(f"iteration {it}: straight {a} resumed {b}")
        for k in ("value", "surrogate"):
            assert b[k] == pytest.approx(a[k], rel=0.1, abs=1e-3), (it, k)


def test_bf16_decode_follows_the_fp32_decode(human_motion_overrides):
    from predictor import load_predictor, predictor_artifact
    from predictor.incremental import IncrementalPredictor

    art = predictor_artifact(compose("predictor_train", human_motion_overrides + SMALL[:12] + ["device=cuda"]))
    n, o, p = 256, 2, 100
    gen = torch.Generator(device="cuda").manual_seed(0)
    clouds = 0.05 * torch.randn(n, o, p, 3, device="cuda", generator=gen) + torch.tensor([0.0, 0.0, 0.05], device="cuda")
    mask = torch.ones(n, o, dtype=torch.bool, device="cuda")
    label = torch.full((n,), 4, dtype=torch.long, device="cuda")
    kp = torch.tensor([0.0, 0.0, 0.25], device="cuda") + 0.02 * torch.randn(n, 5, 3, device="cuda", generator=gen)
    out = {}
    for dtype in (torch.float32, torch.bfloat16):
        inc = IncrementalPredictor(load_predictor(art), n, "cuda", dtype=dtype)
        x, preds = kp.clone(), []
        for _ in range(12):
            x = inc.step(x, clouds, mask, label)
            preds.append(x)
        out[dtype] = torch.stack(preds)
    err = (out[torch.bfloat16] - out[torch.float32]).norm(dim=-1).max()
    step = (out[torch.float32][1:] - out[torch.float32][:-1]).norm(dim=-1).mean()
    print(f"bf16 vs fp32 decode: max fingertip difference {float(err) * 1000:.3f} mm over 12 closed-loop steps "
          f"(mean step {float(step) * 1000:.3f} mm)")
    assert torch.isfinite(out[torch.bfloat16]).all() and float(err) < 0.005


def test_inductor_compiled_update_gives_the_eager_losses(tmp_path):
    run = ["reward=dense", "num_envs=64", "episode_length=8", "agent.num_steps_per_env=8", "agent.minibatch_size=128",
           "agent.algorithm.num_learning_epochs=1", "agent.max_iterations=2", "eval.steps=0", "device=cuda",
           "agent.init_at_random_ep_len=false", "seed=5"]
    eager = train(compose("run", run + ["speed.compile=null", "speed.fused_adam=false"]), run_dir=tmp_path / "eager")
    fast = train(compose("run", run + ["speed.compile=default", "speed.fused_adam=false"]), run_dir=tmp_path / "compiled")
    a, b = eager.curves[0]["loss"], fast.curves[0]["loss"]
    print(f"eager {a}\ncompiled {b}")
    for k in ("value", "surrogate"):
        assert b[k] == pytest.approx(a[k], rel=1e-3, abs=1e-5), k
