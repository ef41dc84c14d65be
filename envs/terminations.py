"""The task's termination terms: failures that end an episode (its yaml's ``terminations``).

Each is a function ``f(env, **params) -> bool [N]`` named as ``{func: "module:attr", params: {...}}``
and loaded by :func:`envs.terms.load_terms` (e.g. ``envs.tasks.base:off_table``). An episode also
ends on the task's success, a time-out or a non-finite world (:class:`envs.env.TrackEnv`).
``Episode/fail_<name>``: the fraction of the episodes ending this step that term ``name`` ended.
"""

from __future__ import annotations

import torch

from envs.terms import TERMINATION, load_terms, task_yaml


class Terminations:
    def __init__(self, env, specs: dict):
        self.env = env
        self.terms = load_terms(env, specs, TERMINATION, "task.terminations", task_yaml(env))
        self.names = [t.name for t in self.terms]
        self.log_keys = [f"Episode/fail_{name}" for name in self.names]

    def compute(self) -> torch.Tensor:
        """[K, N] bool: which of the K terms hold in each world now."""
        if not self.terms:
            return torch.zeros(0, self.env.num_envs, dtype=torch.bool, device=self.env.device)
        return torch.stack([term(self.env) for term in self.terms])

    def episode_log(self, failed: torch.Tensor, ids: torch.Tensor) -> dict[str, torch.Tensor]:
        """``Episode/fail_<name>`` over the ended episodes ``ids`` (``failed``: :meth:`compute` of this step)."""
        return {key: failed[k, ids].float().mean() for k, key in enumerate(self.log_keys)}
