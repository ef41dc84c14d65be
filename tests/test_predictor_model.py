"""Π_h network and its incremental decoder (no data needed): masking, band, streaming equality."""

import pytest
import torch

from trackrl_core.errors import ConfigError
from predictor import IncrementalPredictor, build_model

N, W, O, P = 6, 40, 3, 12


def make(position="relative", **kw):
    torch.manual_seed(0)
    cfg = dict(context=5, layers=2, heads=2, hidden=32, mlp_ratio=2, pointnet=[16, 32], max_objects=4,
               num_points=P, position=position, max_timestep=64)
    m = build_model({**cfg, **kw}).eval()
    with torch.no_grad():  # random non-trivial weights (the head starts at zero)
        for p in m.parameters():
            p.normal_(0, 0.3)
        m.set_normalization([0.0, 0.1, 0.2], [0.2, 0.3, 0.1], [0.01, 0.02, 0.01])
    return m


def inputs(seed=1):
    g = torch.Generator().manual_seed(seed)
    kp = torch.randn(N, W, 5, 3, generator=g) * 0.1
    clouds = torch.randn(N, W, O, P, 3, generator=g) * 0.1
    mask = torch.rand(N, W, O, generator=g) > 0.3
    mask[:, :, 0] = True
    label = torch.randint(1, 22, (N,), generator=g)
    return kp, clouds, mask, label


def test_shapes_meta_and_padding_objects():
    m = make()
    kp, clouds, mask, label = inputs()
    out = m(kp, clouds, mask, label)
    assert out.shape == (N, W, 5, 3) and torch.isfinite(out).all()
    assert m.meta["context"] == 5 and m.meta["max_objects"] == 4 and m.meta["vocab"] == 22
    # a padded (masked) object's cloud never matters; a real one does
    c2 = clouds.clone()
    c2[~mask] += 5.0
    assert torch.allclose(m(kp, c2, mask, label), out, atol=1e-6)
    c3 = clouds.clone()
    c3[:, :, 0] += 0.5
    assert (m(kp, c3, mask, label) - out).abs().max() > 1e-3
    # the order of the object slots carries no meaning (tokens of one step all see each other)
    perm = torch.tensor([2, 0, 1])
    assert torch.allclose(m(kp, clouds[:, :, perm], mask[:, :, perm], label), out, atol=1e-5)


@pytest.mark.parametrize("position", ["relative", "timestep"])
def test_no_token_sees_the_future_and_band(position):
    m = make(position)
    kp, clouds, mask, label = inputs()
    out = m(kp, clouds, mask, label)
    t = 17
    kp2, c2 = kp.clone(), clouds.clone()
    kp2[:, t] += 1.0
    c2[:, t, 0] += 1.0
    out2 = m(kp2, c2, mask, label)
    assert torch.allclose(out2[:, :t], out[:, :t], atol=1e-6)   # past untouched
    assert (out2[:, t:] - out[:, t:]).abs().max() > 1e-3      # present/future react
    # an output depends on exactly the last R = layers*(L-1)+1 steps of its stream
    r = m.cfg.receptive_field
    assert r == 9
    d = (out2 - out).abs().amax(dim=(0, 2, 3))
    assert d[t + r - 1] > 1e-6 and d[t + r:].max() < 1e-7


@pytest.mark.parametrize("position", ["relative", "timestep"])
@pytest.mark.parametrize("mode", ["cached", "recompute"])
def test_incremental_equals_batched_across_resets(position, mode):
    m = make(position)
    kp, clouds, mask, label = inputs()
    ref = m(kp, clouds, mask, label)
    inc = IncrementalPredictor(m, N, "cpu", mode=mode)
    r_step, r_envs = 23, torch.tensor([1, 4])
    outs = []
    for t in range(W):
        if t == r_step:
            inc.reset(r_envs)
        # fewer object slots than max_objects: the decoder pads them
        outs.append(inc.step(kp[:, t], clouds[:, t], mask[:, t], label))
    out = torch.stack(outs, 1)
    keep = torch.tensor([0, 2, 3, 5])
    assert (out[keep] - ref[keep]).abs().max() < 1e-4
    assert (out[r_envs, :r_step] - ref[r_envs, :r_step]).abs().max() < 1e-4
    after = m(kp[r_envs, r_step:], clouds[r_envs, r_step:], mask[r_envs, r_step:], label[r_envs])
    assert (out[r_envs, r_step:] - after).abs().max() < 1e-4
    # and the reset really changed something (the history mattered)
    assert (out[r_envs, r_step + 1:] - ref[r_envs, r_step + 1:]).abs().max() > 1e-3


def test_fewer_streamed_object_slots_is_the_same_function():
    """num_objects=O (< max_objects=4): 2 fewer tokens per step, same outputs as the padded forward."""
    m = make()
    kp, clouds, mask, label = inputs()
    ref = m(kp, clouds, mask, label)
    inc = IncrementalPredictor(m, N, "cpu", num_objects=O)
    assert inc.T == O + 1 < m.cfg.tokens_per_step
    out = torch.stack([inc.step(kp[:, t], clouds[:, t], mask[:, t], label) for t in range(W)], 1)
    assert (out - ref).abs().max() < 1e-4
    with pytest.raises(ConfigError, match="num_objects"):
        IncrementalPredictor(m, N, "cpu", num_objects=5)
    with pytest.raises(ConfigError, match="object slots given"):
        IncrementalPredictor(m, N, "cpu", num_objects=2).step(kp[:, 0], clouds[:, 0], mask[:, 0], label)


def test_reset_by_bool_mask_and_bf16():
    m = make()
    kp, clouds, mask, label = inputs()
    ref = m(kp, clouds, mask, label)
    inc = IncrementalPredictor(m, N, "cpu", dtype=torch.bfloat16)
    for t in range(5):                         # a history of other inputs first: the reset must clear it
        inc.step(kp[:, t].flip(0) + 0.1, clouds[:, t], mask[:, t], label)
    inc.reset(torch.ones(N, dtype=torch.bool))
    out = torch.stack([inc.step(kp[:, t], clouds[:, t], mask[:, t], label) for t in range(12)], 1)
    assert out.dtype == torch.float32
    err = (out - ref[:, :12]).abs().max()
    assert err < 0.05 * ref[:, :12].abs().max()  # bf16 weights/activations: close, not exact


def test_label_out_of_vocabulary_and_bad_shapes():
    m = make()
    kp, clouds, mask, label = inputs()
    inc = IncrementalPredictor(m, N, "cpu")
    bad = label.clone()
    bad[2] = 22
    with pytest.raises(ConfigError, match=r"outside the trained vocabulary 0\.\.21"):
        inc.step(kp[:, 0], clouds[:, 0], mask[:, 0], bad)
    with pytest.raises(ConfigError, match="vocabulary"):
        m(kp, clouds, mask, label - 30)
    with pytest.raises(ConfigError, match="keypoints of shape"):
        inc.step(kp[:, 0, :4], clouds[:, 0], mask[:, 0], label)
    with pytest.raises(ConfigError, match="at most 4"):
        inc.step(kp[:, 0], torch.zeros(N, 5, P, 3), torch.ones(N, 5, dtype=torch.bool), label)
    with pytest.raises(ConfigError, match="position"):
        build_model({"position": "sinusoidal"})


def test_cuda_graph_falls_back_to_the_eager_step_on_cpu():
    m = make()
    kp, clouds, mask, label = inputs()
    ref = m(kp, clouds, mask, label)
    inc = IncrementalPredictor(m, N, "cpu", num_objects=O, cuda_graph=True)
    assert not inc.cuda_graph
    out = torch.stack([inc.step(kp[:, t], clouds[:, t], mask[:, t], label) for t in range(12)], 1)
    assert not inc.graphed and (out - ref[:, :12]).abs().max() < 1e-4
