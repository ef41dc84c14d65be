"""rsl-rl model classes for trackrl's policy and value function: PointNet on object clouds + MLP.

The paper's policy (Method, "Policy Optimization") is an MLP fed with the robot's proprioception and a
PointNet encoding of the objects' point clouds; the released code uses a shared per-point MLP
3->64->64->64 with a max-pool over each object's points. :class:`PointNetMLPModel` is that network as
an rsl-rl model: it subclasses :class:`rsl_rl.models.MLPModel` and only changes how the latent that
feeds the MLP is built (like rsl-rl's own ``CNNModel``), so PPO, storage, normalisation, export and
checkpointing are rsl-rl's unchanged. Configure it with ``class_name: runners.models:PointNetMLPModel``.

Observation layout (the env's stage boundary, ``envs/env.py``):

* 1-D groups (e.g. ``policy`` [N, Dp], ``critic`` [N, Dc]) are concatenated and normalised by rsl-rl's
  empirical normaliser, exactly as in ``MLPModel``;
* cloud groups (names listed in ``cloud_groups``, default ``["cloud"]``) are flat [N, O*P*3] tensors of
  O objects x P points x xyz. Each object's P points go through the shared MLP and are max-pooled
  (order-invariant), giving O x ``pointnet_dims[-1]`` features concatenated after the 1-D latent.
  Point clouds are not normalised (they are metres in the world frame, O(1) already).

Speed options (``conf/speed``; ``pool_first`` on by default for CUDA). ``pool_first``: the last point layer's activation is
applied after the max-pool instead of before — for a non-decreasing activation max(f(y)) = f(max(y)),
in floating point too (rounding is monotone), so the forward is the same while the activation and its
backward run on [N, O, F] instead of [N, O, P, F]; the gradients differ only where points tie after the
activation but not before it (an ELU saturated at -1, where its slope is < 1e-7). ``share_pointnet``
(:meth:`PointNetMLPModel.share_encoders`): the critic uses the actor's encoders, and the critic's call
right after the actor's on the same cloud tensor (unchanged, same weights and grad mode: PPO's ``act``
and update) reuses the actor's encoding: one PointNet pass per minibatch instead of two — a different model (the critic's value loss
trains the actor's encoder), so an explicit option, like rsl-rl's ``share_cnn_encoders``.
"""

from __future__ import annotations

import copy

import torch
import torch.nn as nn
from tensordict import TensorDict

from rsl_rl.models import MLPModel
from rsl_rl.modules import EmpiricalNormalization, HiddenState
from rsl_rl.utils import resolve_nn_activation


# activations f with max(f(y)) == f(max(y)) (non-decreasing); crelu, gelu, swish, mish are not
MONOTONE_ACTIVATIONS = ("elu", "selu", "relu", "lrelu", "tanh", "sigmoid", "softplus", "identity")


class PointNetEncoder(nn.Module):
    """Shared per-point MLP then max-pool over each object's points: [N, O*P*3] -> [N, O*F]."""

    def __init__(self, num_points: int, dims: list[int] | tuple[int, ...] = (64, 64, 64),
                 activation: str = "elu", pool_first: bool = False) -> None:
        super().__init__()
        if pool_first and activation not in MONOTONE_ACTIVATIONS:
            raise ValueError(f"pool_first needs a non-decreasing activation ({', '.join(MONOTONE_ACTIVATIONS)}), "
                             f"got {activation!r}")
        self.num_points = int(num_points)
        self.pool_first = bool(pool_first)
        layers, width = [], 3
        for d in dims:  # an activation after every layer, the last included (PointNet: pool of ReLU features)
            layers += [nn.Linear(width, int(d)), resolve_nn_activation(activation)]
            width = int(d)
        self.point_mlp = nn.Sequential(*layers)
        self.feature_dim = width

    def forward(self, flat_cloud: torch.Tensor) -> torch.Tensor:
        n = flat_cloud.shape[0]
        points = flat_cloud.reshape(n, -1, self.num_points, 3)          # [N, O, P, 3]
        if self.pool_first:   # the same modules (and state_dict), the last activation after the pool
            features = self.point_mlp[-1](self.point_mlp[:-1](points).amax(dim=2))
        else:
            features = self.point_mlp(points).amax(dim=2)                # [N, O, F]
        return features.reshape(n, -1)                                   # [N, O*F]


class PointNetMLPModel(MLPModel):
    """``MLPModel`` whose latent is [normalised 1-D groups, PointNet(cloud groups)]."""

    def __init__(
        self,
        obs: TensorDict,
        obs_groups: dict[str, list[str]],
        obs_set: str,
        output_dim: int,
        hidden_dims: tuple[int, ...] | list[int] = (128, 128, 128, 128),
        activation: str = "elu",
        obs_normalization: bool = False,
        distribution_cfg: dict | None = None,
        cloud_groups: list[str] | tuple[str, ...] = ("cloud",),
        num_points: int = 100,
        pointnet_dims: list[int] | tuple[int, ...] = (64, 64, 64),
        value_normalization: bool = False,
        zero_mean_bias: bool = False,
        pool_first: bool = False,
    ) -> None:
        self.cloud_groups_cfg = list(cloud_groups)
        self.num_points = int(num_points)
        # Sizes the encoders' output before MLPModel.__init__ builds the head from _get_latent_dim();
        # the modules themselves are created after nn.Module.__init__ (torch forbids earlier).
        self._get_obs_dim(obs, obs_groups, obs_set)
        feature_dim = list(pointnet_dims)[-1]
        self.cloud_latent_dim = 0
        for flat_dim in self.cloud_dims:
            if flat_dim % (self.num_points * 3):
                raise ValueError(f"cloud observation of width {flat_dim} is not a multiple of "
                                 f"num_points*3 = {self.num_points * 3}")
            self.cloud_latent_dim += flat_dim // (self.num_points * 3) * feature_dim
        super().__init__(obs, obs_groups, obs_set, output_dim, hidden_dims, activation, obs_normalization,
                         distribution_cfg)
        self.encoders = nn.ModuleDict({g: PointNetEncoder(self.num_points, pointnet_dims, activation, pool_first)
                                       for g in self.obs_groups_cloud})
        self._encoded: dict | None = None   # share_encoders(): the actor's last encoding, read by the critic
        self._reads_encoding = False
        # Value normalisation (critic): the MLP learns returns in units of their running std
        # (rl_games' normalize_value, as the released code trains); forward() hands PPO values in
        # reward units unless ``output_normalized`` is set — by runners.ppo for its update only.
        self.value_normalizer = EmpiricalNormalization(output_dim) if value_normalization else None
        self.output_normalized = False
        if zero_mean_bias:   # the released code's actor starts with zero action means (rsl-rl: a random bias)
            head = [m for m in self.mlp.modules() if isinstance(m, nn.Linear)][-1]
            with torch.no_grad():
                head.bias[:output_dim].zero_()

    def forward(self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: HiddenState = None,
                stochastic_output: bool = False) -> torch.Tensor:
        out = super().forward(obs, masks, hidden_state, stochastic_output)
        if self.value_normalizer is not None and not self.output_normalized:
            return self.value_normalizer.inverse(out)
        return out

    def _get_obs_dim(self, obs: TensorDict, obs_groups: dict[str, list[str]], obs_set: str) -> tuple[list[str], int]:
        """Split the set's groups into 1-D groups (returned, for MLPModel) and cloud groups (stored)."""
        groups_1d, dim_1d, self.obs_groups_cloud, self.cloud_dims = [], 0, [], []
        for group in obs_groups[obs_set]:
            if len(obs[group].shape) != 2:
                raise ValueError(f"PointNetMLPModel needs flat [N, D] observations, got shape "
                                 f"{tuple(obs[group].shape)} for '{group}'")
            if group in self.cloud_groups_cfg:
                self.obs_groups_cloud.append(group)
                self.cloud_dims.append(int(obs[group].shape[-1]))
            else:
                groups_1d.append(group)
                dim_1d += int(obs[group].shape[-1])
        if not groups_1d:
            raise ValueError(f"observation set '{obs_set}' has no 1-D (proprioceptive) group")
        return groups_1d, dim_1d

    def _get_latent_dim(self) -> int:
        return self.obs_dim + self.cloud_latent_dim

    def get_latent(self, obs: TensorDict, masks: torch.Tensor | None = None,
                   hidden_state: HiddenState = None) -> torch.Tensor:
        latent_1d = super().get_latent(obs)
        if not self.obs_groups_cloud:
            return latent_1d
        clouds = [self._encode(g, obs[g]) for g in self.obs_groups_cloud]
        return torch.cat([latent_1d, *clouds], dim=-1)

    def share_encoders(self, actor: "PointNetMLPModel") -> None:
        """Use the ``actor``'s encoders, and its last encoding (see the module docstring) from now on."""
        if not isinstance(actor, PointNetMLPModel):
            raise ValueError(f"share_pointnet needs two PointNetMLPModels, got {type(actor).__name__}")
        mine = {g: d for g, d in zip(self.obs_groups_cloud, self.cloud_dims)}
        theirs = {g: d for g, d in zip(actor.obs_groups_cloud, actor.cloud_dims)}
        if mine != theirs or repr(self.encoders) != repr(actor.encoders):
            raise ValueError(f"share_pointnet needs the same cloud groups and PointNet in actor and critic "
                             f"(got {theirs} and {mine})")
        self.encoders = actor.encoders
        self._encoded = actor._encoded = {}
        self._reads_encoding, actor._reads_encoding = True, False

    def _encode(self, group: str, cloud: torch.Tensor) -> torch.Tensor:
        if self._encoded is None:
            return self.encoders[group](cloud)
        enc = self.encoders[group]
        # a hit: the tensor the actor encoded, unchanged (inference tensors have no version counter, but
        # nothing writes between PPO's actor and critic calls), the same weights (an optimiser step bumps
        # their versions), grad and autocast mode; read once, so the entry never outlives that pair of calls
        key = (None if cloud.is_inference() else cloud._version, tuple(p._version for p in enc.parameters()),
               torch.is_grad_enabled(), torch.is_inference_mode_enabled(), torch.is_autocast_enabled(cloud.device.type))
        if self._reads_encoding:
            hit = self._encoded.pop(group, None)
            return hit[2] if hit is not None and hit[0] is cloud and hit[1] == key else enc(cloud)
        out = enc(cloud)
        self._encoded[group] = (cloud, key, out)
        return out

    def as_jit(self) -> nn.Module:
        raise NotImplementedError("PointNetMLPModel exports to ONNX only (runners/export.py)")

    def as_onnx(self, verbose: bool = False) -> nn.Module:
        return _OnnxPointNetMLPModel(self, verbose)


class _OnnxPointNetMLPModel(nn.Module):
    """Deterministic actor for ONNX: inputs ``obs`` (the 1-D groups concatenated) and one input per
    cloud group; output ``actions``."""

    is_recurrent: bool = False

    def __init__(self, model: PointNetMLPModel, verbose: bool) -> None:
        super().__init__()
        self.verbose = verbose
        self.obs_normalizer = copy.deepcopy(model.obs_normalizer)
        self.encoders = nn.ModuleList([copy.deepcopy(model.encoders[g]) for g in model.obs_groups_cloud])
        self.mlp = copy.deepcopy(model.mlp)
        self.deterministic_output = (model.distribution.as_deterministic_output_module()
                                     if model.distribution is not None else nn.Identity())
        self.obs_dim_1d = model.obs_dim
        self.cloud_groups = list(model.obs_groups_cloud)
        self.cloud_dims = list(model.cloud_dims)

    def forward(self, obs_1d: torch.Tensor, *clouds: torch.Tensor) -> torch.Tensor:
        latent = [self.obs_normalizer(obs_1d)] + [enc(c) for enc, c in zip(self.encoders, clouds)]
        return self.deterministic_output(self.mlp(torch.cat(latent, dim=-1)))

    def get_dummy_inputs(self) -> tuple[torch.Tensor, ...]:
        return (torch.zeros(1, self.obs_dim_1d), *[torch.zeros(1, d) for d in self.cloud_dims])

    @property
    def input_names(self) -> list[str]:
        return ["obs", *self.cloud_groups]

    @property
    def output_names(self) -> list[str]:
        return ["actions"]
