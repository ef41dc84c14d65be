"""rsl-rl's PPO with the per-robot learning-rate cap of the paper's adaptive schedule.

The paper (Results, "Performance across robot embodiments") lowers the *maximum* learning rate of
PPO's adaptive-KL schedule as the action dimension grows (the KL between updates grows with it); the
released code clamps the adaptive rate to [1e-6, 5e-3], 5e-4 for SVH. rsl-rl 5.5.1's ``PPO.update``
adapts the rate inline with fixed clamps [1e-5, 1e-2] (÷1.5 when KL > 2·desired_kl, ×1.5 when
KL < desired_kl/2) and then writes ``self.learning_rate`` into the optimiser.

:class:`CappedLrPPO` changes only that: ``learning_rate`` becomes a property whose setter clamps to
[``min_learning_rate``, ``max_learning_rate``]. Every write rsl-rl makes (constructor, the adaptive
step inside ``update``, ``load`` from a checkpoint) passes through the setter *before* rsl-rl copies
the value into the optimiser's param groups, so the optimiser never sees an uncapped rate. The rest
of PPO (losses, KL, storage, multi-GPU broadcast) is rsl-rl's code, untouched. Note rsl-rl's own
floor of 1e-5 still applies first, so a ``min_learning_rate`` below 1e-5 is never reached.

Configure with ``algorithm.class_name: runners.ppo:CappedLrPPO`` and
``algorithm.max_learning_rate: <robot max_lr>``.
"""

from __future__ import annotations

from rsl_rl.algorithms import PPO


class CappedLrPPO(PPO):
    def __init__(self, *args, max_learning_rate: float = 1e-2, min_learning_rate: float = 1e-5,
                 **kwargs) -> None:
        if not 0.0 < min_learning_rate <= max_learning_rate:
            raise ValueError(f"need 0 < min_learning_rate ({min_learning_rate}) <= max_learning_rate "
                             f"({max_learning_rate})")
        # Set before PPO.__init__, whose `self.learning_rate = learning_rate` goes through the setter.
        self.max_learning_rate = float(max_learning_rate)
        self.min_learning_rate = float(min_learning_rate)
        super().__init__(*args, **kwargs)
        for group in self.optimizer.param_groups:  # the optimiser was built with the uncapped value
            group["lr"] = self.learning_rate

    @property
    def learning_rate(self) -> float:
        return self._learning_rate

    @learning_rate.setter
    def learning_rate(self, value: float) -> None:
        self._learning_rate = min(self.max_learning_rate, max(self.min_learning_rate, float(value)))
