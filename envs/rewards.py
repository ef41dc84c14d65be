"""The reward terms several tasks share, and the reward manager.

A term is a plain function ``f(env, **params) -> Tensor[N]`` or, when it keeps per-world state, a
class built once as ``cls(env, **params)``, called as ``term(env)``, with ``reset(env_ids)`` and
``critic_state() -> Tensor[N, D]``: what the term remembers, which the env appends to the critic's
observation (:func:`envs.observations.critic_state`). A term's reward can depend on that memory (the
closest distance so far, whether a bonus was paid), so a critic that does not see it cannot tell two
worlds apart whose future rewards differ; the loader (:func:`envs.terms.load_term`) refuses a term
with ``reset`` but no ``critic_state``. A term only one task uses lives in that task's module
(cabinet's drawer terms: :mod:`envs.tasks.cabinet`).
The reward is ``scale * (sum_terms weight_i * term_i(env) + task_weight * sum_task_terms weight_j * term_j(env))``.
Config (``conf/reward/<preset>.yaml``)::

    reward:
      scale: 1.0
      task_weight: 1.0                    # λ: the task_terms group's weight (optional, 1 if absent)
      task_terms: ${task.dense_terms}     # the task's own terms (its yaml defines dense/task sets)
      terms:                              # preset-wide terms; a name here overrides task_terms
        energy_arm: {func: envs.rewards:joint_speed_l1, weight: -0.003, params: {part: arm}}

``func`` is "module:attr" (any importable term). Terms read the task state documented in
:mod:`envs.tasks.base` (``env.task.lifted`` ...) and the env's commands (:mod:`envs.commands`: r_track,
:func:`track`, reads Π_h's prediction).
``extras["log"]["Episode_Reward/<name>"]``: mean over the episodes that ended of each weighted
term's episode sum.
"""

from __future__ import annotations

from dataclasses import replace

import torch

from envs.terms import REWARD, Term, load_term, task_yaml
from trackrl_core.errors import ConfigError


# ------------------------------------------------------------------ terms (plain functions)
def joint_speed_l1(env, part: str) -> torch.Tensor:
    """Energy: sum |q_dot| over the robot's ``arm`` or ``hand`` joints (weight < 0 in config)."""
    return env.joint_speed(part).abs().sum(-1)


def lift_height(env, offset: float = 0.05, max_height: float = 0.5) -> torch.Tensor:
    """AllegroKuka lifting reward: clip(offset + z - z0, 0, max) before the object counts as lifted."""
    t = env.task
    z = t.target_pos[:, 2] - t.target_init_pos[:, 2]
    return (offset + z).clamp(0.0, max_height) * (~t.lifted)


def near_goal(env) -> torch.Tensor:
    """1 while the task's goal condition holds (object at the goal / in the bin / drawer open)."""
    return env.task.near_goal.float()


NORMS = ("l2sq", "l1mean")


def tracking_error(prediction: torch.Tensor, keypoints: torch.Tensor, rewarded: torch.Tensor,
                   norm: str) -> torch.Tensor:
    """Per-world distance [N] between predicted and robot keypoints [N, K, 3] over the rewarded slots
    (``rewarded``: a [K] bool mask, or the slots' indices — no host sync on a GPU)."""
    diff = (prediction - keypoints)[:, rewarded]                       # [N, R, 3]
    if norm == "l2sq":
        return diff.square().sum(dim=(1, 2))
    if norm == "l1mean":
        return diff.abs().mean(dim=(1, 2))
    raise ConfigError(f"reward.terms.track.params.norm: unknown norm '{norm}', expected one of {NORMS}")


def track(env, command: str = "pi_h", norm: str = "l2sq") -> torch.Tensor:
    """The paper's tracking reward r_track (Eq. 2) of the step t -> t+1, over the rewarded fingertips:
    -‖k̂ʰ_{t+1} - kʳ_{t+1}‖² (``l2sq``, paper) or -mean |k̂ʰ_{t+1} - kʳ_{t+1}| (``l1mean``, released code).
    k̂ʰ_{t+1} is the command ``command`` (:class:`envs.commands.PredictedKeypoints`: Π_h's prediction
    from the history up to t), kʳ_{t+1} the fingertips after the step (``env.keypoints``)."""
    prediction = env.command_manager.get_command(command).to(env.keypoints.dtype)
    return -tracking_error(prediction, env.keypoints, env.keypoint_rewarded_ids, norm)


def reach(env, sigma: float = 0.1) -> torch.Tensor:
    """Per-step approach reward 1 - tanh(d / sigma), d = mean distance of the rewarded fingertips to
    the target (Isaac Lab dexsuite's position term): an option for staying near the object, which
    the IsaacGymEnvs dense preset does not pay (its fingertip term pays only new records)."""
    d = (env.task.fingertip_dist * env.keypoint_rewarded).sum(-1) / env.keypoint_rewarded.float().sum()
    return 1.0 - torch.tanh(d / float(sigma))


# ------------------------------------------------------------------ stateful terms (classes)
class PerWorldTerm:
    """A stateful term that remembers one value per world (``last``), re-initialised from
    ``current(env)`` at reset and shown to the critic as it is; a subclass defines ``current`` and
    ``__call__`` (the reward, updating ``last``). Task-only ones live in their task's module
    (``envs.tasks.cabinet:OpeningProgress``)."""

    def __init__(self, env):
        self.env = env
        self.last = self.current(env).clone()

    def current(self, env) -> torch.Tensor:
        raise NotImplementedError

    def reset(self, env_ids: torch.Tensor) -> None:
        self.last[env_ids] = self.current(self.env)[env_ids]

    def critic_state(self) -> torch.Tensor:
        return self.last.float().reshape(self.env.num_envs, -1)


class GoalProgress(PerWorldTerm):
    """The paper's sparse reward: (lifted) * ReLU(d_{t-1} - d_t), d = target-to-goal distance."""

    def current(self, env):
        return env.task.goal_dist

    def __call__(self, env):
        d = self.current(env)
        r = (self.last - d).clamp(min=0.0) * env.task.lifted
        self.last = d.clone()
        return r


class GoalDelta(PerWorldTerm):
    """AllegroKuka keypoint-delta after lift: improvement of the closest goal distance so far."""

    def current(self, env):
        return env.task.goal_dist

    def __call__(self, env):
        d = self.current(env)
        lifted = env.task.lifted
        r = (self.last - d).clamp(0.0, 100.0) * lifted
        self.last = torch.where(lifted, torch.minimum(self.last, d), self.last)
        return r


class FingertipDelta(PerWorldTerm):
    """AllegroKuka fingertip-delta: improvement of each rewarded fingertip's closest distance to the
    target so far, summed, before lift (cabinet: the approach to the handle; nothing lifts there)."""

    def current(self, env):
        return env.task.fingertip_dist

    def __call__(self, env):
        d = self.current(env)
        r = ((self.last - d).clamp(0.0, 10.0) * env.keypoint_rewarded).sum(-1) * (~env.task.lifted)
        self.last = torch.minimum(self.last, d)
        return r


class LiftBonus(PerWorldTerm):
    """One-time bonus the first step the target is ``threshold`` above its resting height."""

    def __init__(self, env, threshold: float = 0.15):
        self.threshold = threshold
        super().__init__(env)

    def current(self, env):
        t = env.task
        return (t.target_pos[:, 2] - t.target_init_pos[:, 2]) > self.threshold

    def __call__(self, env):
        now = self.current(env)
        r = (now & ~self.last).float()
        self.last = self.last | now
        return r


# ------------------------------------------------------------------ manager
class RewardManager:
    """The weighted sum of the preset's terms, each loaded once by :func:`envs.terms.load_term`; a
    task term's weight is its yaml weight times λ = ``task_weight`` (module docstring)."""

    def __init__(self, env, cfg: dict):
        cfg = dict(cfg or {})
        task_weight = float(cfg.get("task_weight", 1.0))
        task_terms, preset_terms = dict(cfg.get("task_terms") or {}), dict(cfg.get("terms") or {})
        if not task_terms and not preset_terms:
            raise ConfigError("reward: no terms (reward.terms / reward.task_terms are empty)")
        self.scale = float(cfg["scale"])
        preset = f"reward={cfg['method']}" if "method" in cfg else "the reward preset"
        self.reward_terms: list[Term] = []
        for name, spec in {**task_terms, **preset_terms}.items():   # a preset term overrides a task term
            if name in preset_terms:
                self.reward_terms.append(load_term(env, spec, REWARD, f"reward.terms.{name}", preset))
            else:   # λ weighs the task's terms
                term = load_term(env, spec, REWARD, f"reward.task_terms.{name}", task_yaml(env))
                self.reward_terms.append(replace(term, weight=term.weight * task_weight))
        self.names = [t.name for t in self.reward_terms]
        self.weights = [t.weight for t in self.reward_terms]
        self.stateful = [(t.name, t.func) for t in self.reward_terms if t.stateful]   # (name, instance)
        n = env.num_envs
        self.episode_sums = torch.zeros(len(self.names), n, device=env.device)
        self.last_values = torch.zeros(len(self.names), n, device=env.device)
        self.env = env

    def compute(self, valid: torch.Tensor) -> torch.Tensor:
        """The weighted sum for this step; ``valid`` False zeroes a (non-finite) world's reward."""
        total = torch.zeros(self.env.num_envs, device=self.env.device)
        for i, term in enumerate(self.reward_terms):
            v = term(self.env) * (term.weight * self.scale)
            v = torch.where(valid & torch.isfinite(v), v, 0.0)
            self.last_values[i] = v
            total += v
        self.episode_sums += self.last_values
        return total

    def reset(self, env_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        """Tell stateful terms about reset worlds; return those episodes' per-term mean sums."""
        out = {f"Episode_Reward/{n}": self.episode_sums[i, env_ids].mean()
               for i, n in enumerate(self.names)} if len(env_ids) else {}
        self.episode_sums[:, env_ids] = 0.0
        for _, term in self.stateful:
            term.reset(env_ids)
        return out
