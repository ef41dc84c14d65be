"""AMP-style adversarial distribution matching (the paper's "Adversarial Distribution Matching" baseline).

A discriminator D tells windows of *human* fingertip motion (stage-1 ``human_motion.mcap``,
``motion.npz`` ``fingertips``) from windows of the robot's mapped fingertips (``env.keypoints``) in
policy rollouts; the policy gets a style reward for fooling it, added to the env's task reward
(``reward=amp``: sparse task terms; ``reward=amp_dense``: dense terms, the supplement's AMP-dense row).

LSGAN form (Peng et al. 2021, docs/reference.md §3)::

    L_D   = E_human[(D(x) - 1)^2] + E_policy[(D(x) + 1)^2] + gp * E_human[||dD/dx||^2]
    r_sty = max(0, 1 - 1/4 (D(x) - 1)^2)           (D = 1 -> 1, D = -1 -> 0)

D is an MLP [1024, 512] ReLU with Adam + L2 weight decay 1e-4 (its own optimiser), gp = 10.

Samples. A sample is a window of W consecutive control steps of the rewarded fingertips
(``env.keypoint_rewarded``: the Allegro's synthesised ring slot is not a real fingertip, it would
give D a free tell), made *relative*: minus the fingertip centroid of the window's first frame, so D
sees the hand's motion and shape, not where on the table it happens (human and robot scenes place
objects differently). Features are in decimetres (``feature_scale`` 10) to keep them O(1).
Human windows never cross a sequence boundary; a window that would start before a sequence starts
repeats the first frame, exactly as a robot window does right after a reset (each world's window is
filled with its reset keypoints), so episode starts look alike on both sides.

Plumbing (rsl-rl's PPO is not copied; the style reward enters as rsl-rl adds RND's intrinsic reward):

* The env keeps the robot's windows: the history group ``fingertip_window``
  (:class:`envs.observations.FingertipWindow`, W = ``reward.observations.fingertip_window.steps``),
  whose older steps the critic sees; ``env.step`` returns each world's window *before* the step's
  resets in ``extras["final_obs"]`` (the window an ended episode's last step was rewarded on).
* :class:`AMPPPO` — ``CappedLrPPO`` whose ``process_env_step`` adds ``style_weight`` × r_sty of those
  windows to the env's reward before rsl-rl's PPO stores the transition (zero in worlds the env reset
  for a non-finite state, ``extras["nonfinite"]``), and whose ``update()`` runs rsl-rl's PPO update,
  then trains D (:class:`StyleDiscriminator`) once per iteration on the rollout's windows plus a FIFO
  replay buffer of older policy samples (AMP's replay), against fresh human windows; D's state is
  saved in the checkpoints. ``reward=amp`` selects it through ``reward.algorithm`` (merged over
  ``agent.algorithm`` by ``runners/stage3.py``); ``reward.algorithm.amp_cfg`` holds D's settings.
"""

from __future__ import annotations

import os

import numpy as np
import torch
import torch.nn as nn

from runners.ppo import CappedLrPPO
from trackrl_core.errors import ConfigError


def style_reward(d: torch.Tensor) -> torch.Tensor:
    """LSGAN style reward max(0, 1 - (D - 1)^2 / 4)."""
    return (1.0 - 0.25 * (d - 1.0).square()).clamp(min=0.0)


def discriminator_loss(disc: nn.Module, human: torch.Tensor, policy: torch.Tensor,
                       gp_weight: float) -> tuple[torch.Tensor, dict]:
    """LSGAN loss (targets +1 human, -1 policy) + gradient penalty on the human samples."""
    human = human.detach().clone().requires_grad_(True)
    d_h, d_p = disc(human).squeeze(-1), disc(policy.detach()).squeeze(-1)
    ls = (d_h - 1.0).square().mean() + (d_p + 1.0).square().mean()
    grad = torch.autograd.grad(d_h.sum(), human, create_graph=True)[0]
    gp = grad.square().sum(-1).mean()
    loss = ls + gp_weight * gp
    stats = {"amp_disc": ls, "amp_gp": gp, "amp_d_human": d_h.mean(), "amp_d_policy": d_p.mean()}
    return loss, {k: float(v.detach()) for k, v in stats.items()}


def make_discriminator(in_dim: int, hidden=(1024, 512)) -> nn.Sequential:
    layers, width = [], in_dim
    for h in hidden:
        layers += [nn.Linear(width, int(h)), nn.ReLU()]
        width = int(h)
    layers.append(nn.Linear(width, 1))
    return nn.Sequential(*layers)


def relative_windows(windows: torch.Tensor, scale: float) -> torch.Tensor:
    """[B, W, K, 3] -> [B, W*K*3] features relative to the first frame's fingertip centroid."""
    origin = windows[:, :1].mean(dim=2, keepdim=True)                  # [B, 1, 1, 3]
    return ((windows - origin) * scale).flatten(1)


class HumanWindows:
    """Uniform sampler of human fingertip windows from ``motion.npz`` (train split)."""

    def __init__(self, fingertips: np.ndarray, seq_start: np.ndarray, window: int, slots: torch.Tensor,
                 device, where: str, split: np.ndarray | None = None) -> None:
        lengths = np.diff(seq_start)
        keep = lengths >= window
        if split is not None:
            keep &= split == 0
        if not keep.any():
            raise ConfigError(f"{where}={window}: longer than every (train) human sequence "
                              f"(longest {int(lengths.max()) if len(lengths) else 0} steps); use a shorter "
                              f"window")
        starts, ends = seq_start[:-1][keep], seq_start[1:][keep]
        # one window ending at every frame t in [s+1, e) of a kept sequence [s, e): frames t-W+1..t,
        # clamped at s — as a robot window after its first step from a reset (never all padding)
        first = np.concatenate([np.full(e - s - 1, s) for s, e in zip(starts, ends)])
        begin = np.concatenate([np.arange(s - (window - 2), e - (window - 1)) for s, e in zip(starts, ends)])
        self.first = torch.as_tensor(first, device=device)
        self.begin = torch.as_tensor(begin, device=device)
        self.tips = torch.as_tensor(fingertips, dtype=torch.float32, device=device)[:, slots]
        self.offsets = torch.arange(window, device=device)
        self.num_windows = len(begin)

    def sample(self, n: int, gen: torch.Generator | None = None) -> torch.Tensor:
        pick = torch.randint(0, self.num_windows, (n,), generator=gen, device=self.begin.device)
        idx = torch.maximum(self.begin[pick, None] + self.offsets, self.first[pick, None])
        return self.tips[idx]                                            # [n, W, K, 3]


def load_human_fingertips(human_motion) -> dict:
    """``motion.npz`` of the stage-1 artifact named by ``human_motion`` (its config or an Artifact)."""
    from trackrl_core.artifacts import Artifact
    from data_pipeline import human_motion_artifact, schema

    if isinstance(human_motion, (str, os.PathLike)):
        art = Artifact(human_motion, stage=schema.STAGE, schema_version=schema.SCHEMA_VERSION)
    elif isinstance(human_motion, Artifact):
        art = human_motion
    else:
        art = human_motion_artifact(dict(human_motion))
    return art, art.arrays(schema.MOTION_ATTACHMENT)


WINDOW = "fingertip_window"   # the env's history group of the robot's windows (envs/observations.py)
WINDOW_KEY = f"reward.observations.{WINDOW}.steps"


class StyleDiscriminator:
    """D, its optimiser, the replay of policy samples and the human windows (see module docstring).

    ``slots`` [5] bool: the rewarded fingertips; ``window``: W. The rest is ``reward.algorithm.amp_cfg``:
    ``human_motion`` (stage-1 config {source, preprocess, artifacts_dir} or an artifact path), ``hidden``,
    ``lr``, ``weight_decay``, ``gp``, ``feature_scale``, ``replay_size``, ``batch_size``, ``epochs``, ``seed``.
    """

    def __init__(self, slots: torch.Tensor, window: int, device, human_motion=None, hidden=(1024, 512),
                 lr: float = 1e-4, weight_decay: float = 1e-4, gp: float = 10.0, feature_scale: float = 10.0,
                 replay_size: int = 100_000, batch_size: int = 4096, epochs: int = 1, seed: int = 0,
                 motion: dict | None = None) -> None:
        self.device = torch.device(device)
        self.window, self.scale, self.gp = int(window), float(feature_scale), float(gp)
        self.batch_size, self.epochs = int(batch_size), int(epochs)
        self.slots = torch.as_tensor(slots, dtype=torch.bool, device=self.device)
        self.upstream = {}
        if motion is None:
            if human_motion is None:
                raise ConfigError("reward.algorithm.amp_cfg.human_motion: no stage-1 config or artifact path given")
            art, motion = load_human_fingertips(human_motion)
            self.upstream = {"human_motion": art.digest}
        self.gen = torch.Generator(device=self.device)
        self.gen.manual_seed(int(seed))
        self.human = HumanWindows(motion["fingertips"], motion["seq_start"], self.window, self.slots,
                                  self.device, WINDOW_KEY, motion.get("seq_split"))
        self.num_slots = int(self.slots.sum())
        with torch.random.fork_rng(devices=[]):  # D's init from `seed`, the global RNG untouched
            torch.manual_seed(int(seed))
            self.disc = make_discriminator(self.window * self.num_slots * 3, hidden).to(self.device)
        self.optimizer = torch.optim.Adam(self.disc.parameters(), lr=float(lr), weight_decay=float(weight_decay))
        self.replay = torch.zeros(int(replay_size), self.window * self.num_slots * 3, device=self.device)
        self.replay_count = 0
        self.rollout: list[torch.Tensor] = []

    def features(self, windows: torch.Tensor) -> torch.Tensor:
        return relative_windows(windows, self.scale)

    @torch.no_grad()
    def reward(self, windows: torch.Tensor) -> torch.Tensor:
        """r_sty [N] of the robot's windows [N, W R 3] (the env's ``fingertip_window`` layout); the
        windows are kept as this rollout's policy samples."""
        x = self.features(windows.reshape(windows.shape[0], self.window, self.num_slots, 3))
        self.rollout.append(x.clone())
        return style_reward(self.disc(x).squeeze(-1))

    def _push_replay(self, x: torch.Tensor) -> None:
        n, cap = x.shape[0], self.replay.shape[0]
        if n >= cap:
            self.replay.copy_(x[-cap:])
        else:
            idx = (torch.arange(n, device=self.device) + self.replay_count) % cap
            self.replay[idx] = x
        self.replay_count += n

    def update(self) -> dict[str, float]:
        """Train D once on this rollout's policy samples (+ replay) vs human windows."""
        if not self.rollout:
            return {}
        with torch.inference_mode(False), torch.enable_grad():
            fresh = torch.cat(self.rollout).clone()      # inference tensors -> normal tensors
            self.rollout = []
            stats: dict[str, float] = {}
            n = fresh.shape[0]
            batches = max(1, n // self.batch_size)
            for _ in range(self.epochs):
                perm = torch.randperm(n, generator=self.gen, device=self.device)
                for b in range(batches):
                    policy = fresh[perm[b * self.batch_size:(b + 1) * self.batch_size]]
                    stored = min(self.replay_count, self.replay.shape[0])
                    if stored:  # half fresh, half replayed older samples
                        old = self.replay[torch.randint(0, stored, (policy.shape[0],), generator=self.gen,
                                                        device=self.device)]
                        policy = torch.cat([policy, old])
                    human = self.features(self.human.sample(policy.shape[0], self.gen))
                    loss, stats = discriminator_loss(self.disc, human, policy, self.gp)
                    self.optimizer.zero_grad()
                    loss.backward()
                    self._average_gradients()
                    self.optimizer.step()
            self._push_replay(fresh)
        return stats

    def _average_gradients(self) -> None:
        """Multi-GPU (torchrun, one env shard per rank): D's gradients are averaged over the ranks, as
        rsl-rl does for the policy; D starts identical everywhere (same ``seed``), so it stays so."""
        import torch.distributed as dist

        if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size() == 1:
            return
        for p in self.disc.parameters():
            if p.grad is not None:
                dist.all_reduce(p.grad, op=dist.ReduceOp.SUM)
                p.grad /= dist.get_world_size()

    def state_dict(self) -> dict:
        return {"disc": self.disc.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.disc.load_state_dict(state["disc"])
        self.optimizer.load_state_dict(state["optimizer"])


class AMPPPO(CappedLrPPO):
    """PPO (rsl-rl, with the lr cap) + the style reward and one discriminator update per iteration
    (see module docstring). ``amp_cfg``: :class:`StyleDiscriminator`'s settings; ``style_weight``:
    r_sty's weight in the reward PPO learns from (the env's reward is already × ``reward.scale``)."""

    amp: StyleDiscriminator

    def __init__(self, *args, amp_cfg: dict | None = None, style_weight: float = 1.0, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if not amp_cfg:
            raise ConfigError("agent.algorithm.amp_cfg: AMPPPO needs the discriminator's settings (reward=amp)")
        self.amp_cfg, self.style_weight = dict(amp_cfg), float(style_weight)
        self._style_sum, self._style_steps = 0.0, 0

    @staticmethod
    def construct_algorithm(obs, env, cfg, device):
        if WINDOW not in obs.keys():
            raise ConfigError(f"agent.algorithm.class_name={cfg['algorithm'].get('class_name')}: the env offers no "
                              f"'{WINDOW}' observation group ({WINDOW_KEY}; use reward=amp or reward=amp_dense)")
        alg = CappedLrPPO.construct_algorithm(obs, env, cfg, device)
        slots = torch.as_tensor(env.keypoint_rewarded, dtype=torch.bool)
        width, per_step = int(obs[WINDOW].shape[1]), 3 * int(slots.sum())
        alg.amp = StyleDiscriminator(slots, width // per_step, device, **alg.amp_cfg)
        alg.upstream = dict(alg.amp.upstream)
        return alg

    def process_env_step(self, obs, rewards, dones, extras) -> None:
        style = self.amp.reward(extras["final_obs"][WINDOW].to(self.device)) * self.style_weight
        valid = ~extras["nonfinite"].to(self.device)   # the env's rule: a non-finite world's reward is 0
        style = torch.where(valid & torch.isfinite(style), style, torch.zeros_like(style))
        self.added_rewards = style
        self._style_sum, self._style_steps = self._style_sum + style.mean(), self._style_steps + 1
        super().process_env_step(obs, rewards + style, dones, extras)

    def update(self) -> dict[str, float]:
        losses = super().update()
        losses.update(self.amp.update())
        if self._style_steps:   # the mean weighted style reward per world-step of the rollout
            losses["amp_style_reward"] = float(self._style_sum / self._style_steps)
        self._style_sum, self._style_steps = 0.0, 0
        return losses

    def save(self) -> dict:
        out = super().save()
        out["amp_state_dict"] = self.amp.state_dict()
        return out

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        state = loaded_dict.get("amp_state_dict") or (loaded_dict.get("amp_state_dicts") or [None])[0]
        if state is not None:   # (a list of one: checkpoints written while D lived in a reward term)
            self.amp.load_state_dict(state)
        return super().load(loaded_dict, load_cfg, strict)
