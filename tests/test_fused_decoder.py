"""The fused Π_h decode step (predictor/fused.py) against today's ring decoder and the batched forward:
float32 on the CPU over streams with resets of some worlds mid-stream; the CUDA graph on CUDA."""

import pytest
import torch

from trackrl_core.errors import ConfigError
from predictor import FusedDecoder, IncrementalPredictor

from tests.test_predictor_model import N, O, inputs, make


def stream(dec, kp, clouds, mask, label, resets):
    """Decode the whole stream; ``resets`` {step: ids or bool mask} reset those worlds before that step."""
    outs = []
    for t in range(kp.shape[1]):
        if t in resets:
            dec.reset(resets[t])
        outs.append(dec.step(kp[:, t], clouds[:, t], mask[:, t], label))
    return torch.stack(outs, 1)


RESETS = {7: torch.tensor([1, 4]), 23: torch.tensor([True, False, False, True, False, True])}


@pytest.mark.parametrize("position", ["relative", "timestep"])
@pytest.mark.parametrize("attention", ["sdpa", "reduce"])
def test_fused_equals_the_ring_decoder_and_the_batched_forward_across_resets(position, attention):
    m = make(position)
    kp, clouds, mask, label = inputs()
    ring = stream(IncrementalPredictor(m, N, "cpu", num_objects=O), kp, clouds, mask, label, RESETS)
    fused = stream(FusedDecoder(m, N, "cpu", num_objects=O, attention=attention), kp, clouds, mask, label, RESETS)
    assert (fused - ring).abs().max() < 1e-5
    # the batched forward over each world's stream since its last reset
    ref = m(kp, clouds, mask, label)
    never = torch.tensor([2])
    assert (fused[never] - ref[never]).abs().max() < 1e-4
    for w, since in ((0, 23), (1, 7), (3, 23), (4, 7), (5, 23)):
        after = m(kp[w:w + 1, since:], clouds[w:w + 1, since:], mask[w:w + 1, since:], label[w:w + 1])
        assert (fused[w:w + 1, since:] - after).abs().max() < 1e-4, w
    # the resets mattered: without them the outputs differ
    plain = stream(FusedDecoder(m, N, "cpu", num_objects=O, attention=attention), kp, clouds, mask, label, {})
    assert (plain[1, 8:] - fused[1, 8:]).abs().max() > 1e-4


def test_all_object_slots_and_a_full_reset_and_bf16():
    m = make()
    kp, clouds, mask, label = inputs()
    resets = {0: None, 15: torch.ones(N, dtype=torch.bool)}
    ring = stream(IncrementalPredictor(m, N, "cpu"), kp, clouds, mask, label, resets)   # pads to max_objects
    fused = FusedDecoder(m, N, "cpu")
    assert fused.T == m.cfg.tokens_per_step
    assert (stream(fused, kp, clouds, mask, label, resets) - ring).abs().max() < 1e-5
    half = stream(FusedDecoder(m, N, "cpu", dtype=torch.bfloat16, num_objects=O), kp[:, :12], clouds[:, :12],
                  mask[:, :12], label, {})
    assert half.dtype == torch.float32
    err = (half - ring[:, :12]).abs().max()
    assert 0 < err < 0.05 * ring[:, :12].abs().max()   # bf16 weights and caches: close, not exact


def test_the_compiled_step_is_the_same_function(monkeypatch):
    # inductor's CPU codegen takes minutes on this box; aot_eager traces the same graphs (dynamo +
    # AOTAutograd over the blocks passed as arguments) without generating kernels
    real = torch.compile
    monkeypatch.setattr(torch, "compile", lambda fn, mode=None, **kw: real(fn, backend="aot_eager", **kw))
    torch._dynamo.reset()
    m = make()
    kp, clouds, mask, label = inputs()
    eager = stream(FusedDecoder(m, N, "cpu", num_objects=O), kp[:, :12], clouds[:, :12], mask[:, :12], label, RESETS)
    from torch._dynamo.utils import counters

    for attention in ("sdpa", "reduce"):
        torch._dynamo.reset()
        counters.clear()
        dec = FusedDecoder(m, N, "cpu", num_objects=O, attention=attention, compile="default")
        outs = []
        for t in range(12):   # called inside and outside inference mode, as the RL loop's callers do
            if t in RESETS:
                dec.reset(RESETS[t])
            with torch.inference_mode(t % 3 == 1):
                outs.append(dec.step(kp[:, t], clouds[:, t].clone(), mask[:, t], label))
        assert (torch.stack(outs, 1) - eager).abs().max() < 1e-5, attention
        # embedding, q/k/v (all layers), attention + MLP (the others; the last layer's single query), readout:
        # compiled once each, never again whatever the caller's mode
        assert counters["stats"]["unique_graphs"] == 5 and not counters["graph_break"], dict(counters["stats"])
    torch._dynamo.reset()


def test_bad_options_and_inputs_are_refused():
    m = make()
    kp, clouds, mask, label = inputs()
    with pytest.raises(ConfigError, match="attention="):
        FusedDecoder(m, N, attention="flex")
    with pytest.raises(ConfigError, match="compile="):
        FusedDecoder(m, N, compile="reduce-overhead")
    with pytest.raises(ConfigError, match="num_objects"):
        FusedDecoder(m, N, num_objects=5)
    dec = FusedDecoder(m, N, num_objects=O)
    with pytest.raises(ConfigError, match="keypoints of shape"):
        dec.step(kp[:, 0, :4], clouds[:, 0], mask[:, 0], label)
    with pytest.raises(ConfigError, match="bool mask of shape"):
        dec.reset(torch.ones(N + 1, dtype=torch.bool))
    bad = label.clone()
    bad[0] = 22
    with pytest.raises(ConfigError, match="outside the trained vocabulary"):
        dec.step(kp[:, 0], clouds[:, 0], mask[:, 0], bad)


def test_cuda_graph_falls_back_to_the_eager_step_on_cpu():
    m = make()
    dec = FusedDecoder(m, N, "cpu", num_objects=O, cuda_graph=True)
    assert not dec.cuda_graph
    kp, clouds, mask, label = inputs()
    out = stream(dec, kp[:, :5], clouds[:, :5], mask[:, :5], label, {})
    assert not dec.graphed and (out - m(kp[:, :5], clouds[:, :5], mask[:, :5], label)).abs().max() < 1e-4


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("attention", ["sdpa", "reduce"])
def test_the_cuda_graph_replays_the_eager_step(attention):
    """Captured after two warm-up steps, replayed with resets (index and bool) between replays: the
    same outputs as the eager fused step and, in float32, as the ring decoder."""
    m = make()
    kp, clouds, mask, label = (x.cuda() for x in inputs())
    resets = {k: v.cuda() for k, v in RESETS.items()}
    for dtype, tol in ((torch.float32, 1e-4), (torch.bfloat16, 0.0)):
        eager = stream(FusedDecoder(m, N, "cuda", dtype, num_objects=O, attention=attention), kp, clouds, mask,
                       label, resets)
        dec = FusedDecoder(m, N, "cuda", dtype, num_objects=O, attention=attention, cuda_graph=True)
        graphed = stream(dec, kp, clouds, mask, label, resets)
        assert dec.graphed
        assert (graphed - eager).abs().max() <= max(tol, 1e-6), dtype
    ring = stream(IncrementalPredictor(m, N, "cuda", num_objects=O), kp, clouds, mask, label, resets)
    fused = stream(FusedDecoder(m, N, "cuda", num_objects=O, attention=attention, cuda_graph=True), kp, clouds,
                   mask, label, resets)
    assert (fused - ring).abs().max() < 1e-4
