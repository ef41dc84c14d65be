"""Policy/value model classes (PointNet + MLP as rsl-rl models), the lr cap, the ONNX export."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from runners.models import PointNetEncoder, PointNetMLPModel
from runners.export import export_actor_onnx, run_onnx

torch.set_num_threads(1)
N, O, P, DP, DC, A = 6, 2, 100, 30, 9, 23
GROUPS = {"actor": ["policy", "cloud"], "critic": ["policy", "cloud", "critic"]}
GAUSS = {"class_name": "GaussianDistribution", "init_std": 1.0, "std_type": "log"}


def _obs(seed=0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict({"policy": torch.randn(N, DP, generator=g), "cloud": torch.randn(N, O * P * 3, generator=g),
                       "critic": torch.randn(N, DC, generator=g)}, batch_size=[N])


def test_shapes_and_layers():
    obs = _obs()
    actor = PointNetMLPModel(obs, GROUPS, "actor", A, obs_normalization=True, distribution_cfg=GAUSS)
    critic = PointNetMLPModel(obs, GROUPS, "critic", 1, hidden_dims=[512, 256, 128], obs_normalization=True)
    assert actor(obs).shape == (N, A) and actor(obs, stochastic_output=True).shape == (N, A)
    assert critic(obs).shape == (N, 1)
    # 1-D groups normalised (policy only for the actor), cloud through PointNet: O objects x 64 features
    assert actor.obs_groups == ["policy"] and actor.obs_dim == DP
    assert critic.obs_groups == ["policy", "critic"] and critic.obs_dim == DP + DC
    linears = [m for m in actor.mlp if isinstance(m, torch.nn.Linear)]
    assert [l.in_features for l in linears] == [DP + O * 64, 128, 128, 128, 128] and linears[-1].out_features == A
    enc = [m for m in actor.encoders["cloud"].point_mlp if isinstance(m, torch.nn.Linear)]
    assert [(l.in_features, l.out_features) for l in enc] == [(3, 64), (64, 64), (64, 64)]
    with pytest.raises(ValueError, match="multiple of"):
        PointNetMLPModel(obs, GROUPS, "actor", A, num_points=7)


def test_zero_mean_bias_starts_the_action_means_at_zero():
    obs = _obs()
    torch.manual_seed(0)
    drawn = PointNetMLPModel(obs, GROUPS, "actor", A, distribution_cfg=GAUSS)
    torch.manual_seed(0)
    zeroed = PointNetMLPModel(obs, GROUPS, "actor", A, distribution_cfg=GAUSS, zero_mean_bias=True)
    head = lambda m: [l for l in m.mlp if isinstance(l, torch.nn.Linear)][-1]
    assert head(drawn).bias.abs().sum() > 0 and torch.count_nonzero(head(zeroed).bias) == 0
    assert torch.equal(head(drawn).weight, head(zeroed).weight)   # only the bias differs
    zero_in = TensorDict({k: torch.zeros_like(v) for k, v in obs.items()}, batch_size=[N])
    assert torch.allclose(zeroed(zero_in) - drawn(zero_in), -head(drawn).bias.expand(N, A), atol=1e-5)


def test_pointnet_is_invariant_to_point_order_only():
    torch.manual_seed(0)
    enc = PointNetEncoder(P)
    cloud = torch.randn(N, O, P, 3)
    perm = cloud[:, :, torch.randperm(P)]
    f, fp = enc(cloud.reshape(N, -1)), enc(perm.reshape(N, -1))
    torch.testing.assert_close(f, fp)
    moved = cloud.clone()
    moved[:, 1, 0] += 10.0                                     # push one point of object 1 far out
    diff = (enc(moved.reshape(N, -1)) - f).abs().reshape(N, O, -1).sum(-1)
    assert (diff[:, 0] == 0).all() and (diff[:, 1] > 0).all()  # object 0's features untouched


def test_capped_lr_ppo_clamps_every_write():
    from rsl_rl.storage import RolloutStorage
    from runners.ppo import CappedLrPPO

    obs = _obs()
    actor = PointNetMLPModel(obs, GROUPS, "actor", A, distribution_cfg=GAUSS)
    critic = PointNetMLPModel(obs, GROUPS, "critic", 1)
    storage = RolloutStorage("rl", N, 2, obs, [A], "cpu")
    alg = CappedLrPPO(actor, critic, storage, learning_rate=1e-2, max_learning_rate=5e-4, min_learning_rate=1e-6)
    assert alg.learning_rate == 5e-4 and alg.optimizer.param_groups[0]["lr"] == 5e-4
    alg.learning_rate = min(1e-2, alg.learning_rate * 1.5)   # what PPO.update does when KL is small
    assert alg.learning_rate == 5e-4
    alg.learning_rate = 1e-9
    assert alg.learning_rate == 1e-6
    with pytest.raises(ValueError):
        CappedLrPPO(actor, critic, storage, max_learning_rate=1e-5, min_learning_rate=1e-4)


def test_onnx_export_matches_torch(tmp_path):
    obs = _obs()
    actor = PointNetMLPModel(obs, GROUPS, "actor", A, obs_normalization=True, distribution_cfg=GAUSS)
    actor.update_normalization(obs)
    actor.eval()
    path = export_actor_onnx(actor, tmp_path / "policy.onnx")
    out = run_onnx(path, {"obs": obs["policy"].numpy(), "cloud": obs["cloud"].numpy()})
    np.testing.assert_allclose(out, actor(obs).detach().numpy(), atol=1e-5)
