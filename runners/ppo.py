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

Configure with ``algorithm.class_name: runners.ppo:CappedLrPPO`` (conf/agent/ppo.yaml).
"""

from __future__ import annotations

from typing import Callable

import torch
from rsl_rl.algorithms import PPO

ACTION_SOFT_BOUND = 1.1   # rl_games' soft bound of the bounds loss (actions are clipped to [-1, 1])


class CappedLrPPO(PPO):
    def __init__(self, *args, max_learning_rate: float = 1e-2, min_learning_rate: float = 1e-5,
                 bounds_loss_coef: float = 0.0, **kwargs) -> None:
        if not 0.0 < min_learning_rate <= max_learning_rate:
            raise ValueError(f"need 0 < min_learning_rate ({min_learning_rate}) <= max_learning_rate "
                             f"({max_learning_rate})")
        if not bounds_loss_coef >= 0.0:
            raise ValueError(f"bounds_loss_coef must be >= 0, got {bounds_loss_coef}")
        # Set before PPO.__init__, whose `self.learning_rate = learning_rate` goes through the setter.
        self.max_learning_rate = float(max_learning_rate)
        self.min_learning_rate = float(min_learning_rate)
        super().__init__(*args, **kwargs)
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
            self._extra_stats.setdefault(name, []).append(float(loss.detach()))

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
            losses[name] = sum(vals) / len(vals) if vals else 0.0
        if norm is not None:
            losses["value_std"] = float(norm.std.mean())   # running std of returns (reward units)
        return losses
