"""rsl-rl's PPO at the released code's scale: a capped adaptive learning rate, normalised values,
and extra loss terms (the bounds loss; baselines add theirs).

Learning-rate cap. The paper (Results, "Performance across robot embodiments") lowers the *maximum*
learning rate of PPO's adaptive-KL schedule as the action dimension grows; the released code clamps
the adaptive rate to [1e-6, 5e-3], 5e-4 for SVH. rsl-rl 5.5.1's ``PPO.update`` adapts the rate
inline with fixed clamps [1e-5, 1e-2] and then writes ``self.learning_rate`` into the optimiser.
Here ``learning_rate`` is a property whose setter clamps to [``min_learning_rate``,
``max_learning_rate``]: every write rsl-rl makes (constructor, the adaptive step, ``load``) passes
through it before rsl-rl copies the value into the optimiser. rsl-rl's own floor 1e-5 applies first.

Value normalisation. The released code (rl_games ``normalize_value``) trains the critic on returns
divided by their running std. With the critic built with ``value_normalization: true``
(:class:`runners.models.PointNetMLPModel`), :meth:`CappedLrPPO.update` — before rsl-rl's update —
updates the critic's running return statistics with this rollout's returns and rewrites the
rollout's stored values and returns in normalised units; during rsl-rl's update the critic outputs
normalised values (``output_normalized``), so the value loss and its clip (``clip_param``) act on
values of about unit scale. GAE itself (``compute_returns``) ran before, in reward units, with the
critic's de-normalised outputs. Advantages are normalised by rsl-rl (over the whole batch).

Extra losses. ``extra_losses`` holds callables returning a scalar loss on the current minibatch
(or None); they are added to PPO's loss without copying ``PPO.update``: the optimiser's
``zero_grad`` — which rsl-rl calls after the minibatch's forward pass and before
``loss.backward()`` — is wrapped to back-propagate them first (gradients accumulate, then rsl-rl
clips and steps). ``bounds_loss_coef > 0`` adds the released code's bounds loss (rl_games):
``coef * mean(sum(relu(mu - 1.1)² + relu(-1.1 - mu)²))`` on the actor's action means, which keeps
the means inside the action box the env clips to. ``DAPGPPO`` adds its behaviour-cloning term.
Each extra loss is reported in the update's loss dict under its name.

Speed options (``conf/speed``, set by :func:`runners.speed.apply_speed`; fused Adam, compile and the
pool-first PointNet are ``auto``: on for CUDA, off on the CPU; share_pointnet is off).
``fused_optimizer``: the optimiser rebuilt with ``fused=True`` (one kernel per step for all
parameters instead of a multi-tensor loop; same update up to float rounding). ``share_pointnet``: the
critic uses the actor's PointNet (:meth:`runners.models.PointNetMLPModel.share_encoders`; a different
model); the optimiser then holds each shared parameter once. :meth:`compile` is rsl-rl's
``torch.compile`` of actor and critic with static shapes (the rollout's and the minibatch's batch sizes
are fixed: one specialised graph each instead of a dynamic-shape graph), after a one-line check that
``torch.compile`` works on this device at all; with the bf16 update it needs ``pool_first`` (see
:meth:`compile`). The extra losses' values are kept on the device until
the end of the update (no host sync per minibatch of ours; rsl-rl's own ``.item()`` calls remain).

Configure with ``algorithm.class_name: runners.ppo:CappedLrPPO`` (conf/agent/ppo.yaml).
"""

from __future__ import annotations

import inspect
import warnings
from itertools import chain
from typing import Callable

import torch
from rsl_rl.algorithms import PPO

from runners.models import PointNetEncoder
from trackrl_core.errors import ConfigError

ACTION_SOFT_BOUND = 1.1   # rl_games' soft bound of the bounds loss (actions are clipped to [-1, 1])


class CappedLrPPO(PPO):
    # a reward this algorithm adds to the env's in process_env_step (AMPPPO's style reward), [N], or
    # None; the runner's logger adds it to the returns it logs (runners/runner.py: CurveLogger)
    added_rewards: torch.Tensor | None = None

    def __init__(self, *args, max_learning_rate: float = 1e-2, min_learning_rate: float = 1e-5,
                 bounds_loss_coef: float = 0.0, fused_optimizer: bool = False, share_pointnet: bool = False,
                 **kwargs) -> None:
        if not 0.0 < min_learning_rate <= max_learning_rate:
            raise ValueError(f"need 0 < min_learning_rate ({min_learning_rate}) <= max_learning_rate "
                             f"({max_learning_rate})")
        if not bounds_loss_coef >= 0.0:
            raise ValueError(f"bounds_loss_coef must be >= 0, got {bounds_loss_coef}")
        # Set before PPO.__init__, whose `self.learning_rate = learning_rate` goes through the setter.
        self.max_learning_rate = float(max_learning_rate)
        self.min_learning_rate = float(min_learning_rate)
        if share_pointnet:   # before PPO.__init__ builds the optimiser; args[:2] / kwargs: actor, critic
            actor, critic = (args[0], args[1]) if len(args) >= 2 else (kwargs["actor"], kwargs["critic"])
            critic.share_encoders(actor)
        with warnings.catch_warnings():   # shared parameters appear twice in rsl-rl's chain; rebuilt below
            warnings.filterwarnings("ignore", message=".*duplicate parameters.*")
            super().__init__(*args, **kwargs)
        self.fused_optimizer = bool(fused_optimizer)
        if share_pointnet or fused_optimizer:
            self.optimizer = self._rebuilt_optimizer(self.fused_optimizer)
        for group in self.optimizer.param_groups:  # the optimiser was built with the uncapped value
            group["lr"] = self.learning_rate
        self.bounds_loss_coef = float(bounds_loss_coef)
        self.extra_losses: dict[str, Callable[[], torch.Tensor | None]] = {}
        if self.bounds_loss_coef > 0.0:
            self.extra_losses["bounds"] = self.bounds_loss
        self._in_update, self._extra_stats = False, {}
        self._zero_grad = self.optimizer.zero_grad
        self.optimizer.zero_grad = self._zero_grad_then_extra_losses

    @property
    def learning_rate(self) -> float:
        return self._learning_rate

    @learning_rate.setter
    def learning_rate(self, value: float) -> None:
        self._learning_rate = min(self.max_learning_rate, max(self.min_learning_rate, float(value)))

    # ------------------------------------------------------------ extra losses
    def bounds_loss(self) -> torch.Tensor:
        mu = self.actor.output_mean
        out = (mu - ACTION_SOFT_BOUND).clamp(min=0.0).square() + (-ACTION_SOFT_BOUND - mu).clamp(min=0.0).square()
        return self.bounds_loss_coef * out.sum(dim=-1).mean()

    def _zero_grad_then_extra_losses(self, set_to_none: bool = True) -> None:
        self._zero_grad(set_to_none=set_to_none)
        if not self._in_update:
            return
        for name, fn in self.extra_losses.items():
            loss = fn()
            if loss is None:
                continue
            # retain_graph: a term may share the minibatch's graph with PPO's loss (bounds loss)
            loss.backward(retain_graph=True)
            self._extra_stats.setdefault(name, []).append(loss.detach())   # read once, after the update

    # ------------------------------------------------------------ update
    def update(self) -> dict[str, float]:
        norm = getattr(self.critic, "value_normalizer", None)
        if norm is not None:
            st = self.storage
            with torch.no_grad():
                norm.update(st.returns.reshape(-1, st.returns.shape[-1]))
                st.values.copy_(norm(st.values))
                st.returns.copy_(norm(st.returns))
            self.critic.output_normalized = True
        self._in_update, self._extra_stats = True, {}
        try:
            losses = super().update()
        finally:
            self._in_update = False
            if norm is not None:
                self.critic.output_normalized = False
        for name in self.extra_losses:
            vals = self._extra_stats.get(name, [])
            losses[name] = float(torch.stack(vals).double().mean()) if vals else 0.0
        if norm is not None:
            losses["value_std"] = float(norm.std.mean())   # running std of returns (reward units)
        return losses

    # ------------------------------------------------------------ speed options
    def _rebuilt_optimizer(self, fused: bool) -> torch.optim.Optimizer:
        """rsl-rl's optimiser class over each parameter once, ``fused=True`` if asked."""
        cls = type(self.optimizer)
        params = list({id(p): p for p in chain(self.actor.parameters(), self.critic.parameters())}.values())
        kwargs = {}
        if fused:
            if "fused" not in inspect.signature(cls).parameters:
                raise ConfigError(f"speed.fused_adam: torch {torch.__version__}'s {cls.__name__} has no fused "
                                  f"implementation (agent.algorithm.optimizer: adam or adamw)")
            kwargs["fused"] = True
        try:
            return cls(params, lr=self.learning_rate, **kwargs)
        except (RuntimeError, ValueError) as e:   # e.g. a device without a fused kernel
            raise ConfigError(f"speed.fused_adam: torch refused a fused {cls.__name__} on {self.device} "
                              f"({str(e).splitlines()[0]})") from None

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        out = super().load(loaded_dict, load_cfg, strict)
        # torch's load_state_dict takes every group key from the checkpoint, "fused" and "foreach"
        # included: this run's choice, not the checkpoint writer's, picks the implementation
        for group in self.optimizer.param_groups:
            if "fused" in group:
                group["fused"] = True if self.fused_optimizer else None
                if self.fused_optimizer:
                    group["foreach"] = None
        return out

    def compile(self, mode: str | None = None) -> None:
        if mode is None:
            return super().compile(None)
        if mode in ("reduce-overhead", "max-autotune"):   # rsl-rl's reason: replay overwrites the outputs
            raise ConfigError(f"speed.compile={mode}: CUDA-graph modes are incompatible with PPO's actor/critic "
                              f"calls; use default, max-autotune-no-cudagraphs or null")
        # inductor (torch 2.13, CPU) back-propagates the PointNet's activation-then-max-pool under bf16 or
        # fp16 autocast to NaN gradients (eager and aot_eager: finite); with the pool first the compiled
        # gradients match eager's. pool_first is the same forward, so it is required, not substituted.
        plain_pool = [m for m in chain(self._raw_actor.modules(), self._raw_critic.modules())
                      if isinstance(m, PointNetEncoder) and not m.pool_first]
        if self.use_mixed_precision and plain_pool:
            raise ConfigError(f"speed.compile={mode} with agent.algorithm.use_mixed_precision=true needs "
                              f"speed.pool_first=true (inductor gives NaN PointNet gradients in bf16 otherwise)")
        check_compile(mode, str(self.device))
        self.actor = torch.compile(self._raw_actor, mode=mode, dynamic=False)
        self.critic = torch.compile(self._raw_critic, mode=mode, dynamic=False)


def check_compile(mode: str, device: str) -> None:
    """One line (ConfigError) if ``torch.compile`` cannot build a kernel here (no compiler, no triton,
    an unknown mode), instead of a traceback at the rollout's first forward pass."""
    try:
        x = torch.ones(4, device=device)
        torch.compile(lambda t: torch.nn.functional.elu(t) * 2.0, mode=mode, dynamic=False)(x)
    except Exception as e:  # noqa: BLE001  (inductor raises many kinds; all mean "not here")
        msg = str(e).strip().splitlines()
        raise ConfigError(f"speed.compile={mode}: torch.compile is unavailable on {device} "
                          f"({type(e).__name__}: {msg[0] if msg else ''})") from None
