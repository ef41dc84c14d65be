"""Stage 3: rsl-rl's OnPolicyRunner built from the Hydra config, with resume and training curves.

Pieces (all rsl-rl mechanisms, no fork of PPO or of the runner loop):

* :func:`train_cfg_from` turns the ``agent`` group into the dict rsl-rl wants (``OmegaConf.to_container``
  first: the runner mutates it), deriving ``num_mini_batches`` from ``minibatch_size`` and the batch.
* :class:`TrackrlRunner` (an ``OnPolicyRunner`` subclass) records one row of training curves per
  iteration (through :class:`CurveLogger`, an rsl-rl ``Logger`` subclass) and stores the curves and the
  torch RNG state in each checkpoint's ``infos``, so a resumed run continues both.
* :class:`InstrumentedEnv` wraps the env (still an rsl-rl ``VecEnv``): it adds the tracking term's
  log (r_track, Π_h error in mm) to ``extras["log"]``, measures end-to-end env-steps/s and, with
  ``profile=true``, the share of step time spent in Π_h.

Resume: ``resume=true`` loads the newest ``model_<it>.pt`` in the run folder (actor, critic with
their observation normalisers, optimiser, learning rate, curves, RNG) and runs iterations
``it+1 .. max_iterations-1``, so an interrupted run ends with the same iteration count as a straight
one. rsl-rl's own ``learn`` would restart at ``it`` (repeating it); we set the counter to ``it+1``.
Under torchrun every rank loads the same checkpoint (rank 0 wrote it; rsl-rl broadcasts rank 0's
parameters before learning); only rank 0 restores the saved RNG state, the others keep their own
rank-seeded streams (restoring rank 0's stream would make every rank sample the same noise).
Rank 0 alone writes TensorBoard and checkpoints (``writer=False`` elsewhere, as rsl-rl's own gate).
"""

from __future__ import annotations

import glob
import os
import re
import time
from pathlib import Path

import torch

from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils.logger import Logger

from trackrl.errors import ConfigError, TrackrlError

CHECKPOINT_RE = re.compile(r"model_(\d+)\.pt$")


class TimeBudgetReached(Exception):
    """Raised by :class:`CurveLogger` after the iteration that used up ``agent.max_minutes``."""

    def __init__(self, iteration: int) -> None:
        super().__init__(f"time budget reached after iteration {iteration}")
        self.iteration = iteration


def train_cfg_from(agent: dict, num_envs: int) -> dict:
    """rsl-rl runner dict from the ``agent`` config group (a plain dict; copied, not mutated)."""
    import copy

    cfg = copy.deepcopy(agent)
    minibatch = int(cfg.pop("minibatch_size", 0) or 0)
    batch = int(cfg["num_steps_per_env"]) * int(num_envs)
    if minibatch > 0:
        cfg["algorithm"]["num_mini_batches"] = max(1, batch // minibatch)
    cfg.pop("max_iterations", None)
    cfg.pop("max_minutes", None)
    cfg.pop("init_at_random_ep_len", None)
    return cfg


def latest_checkpoint(run_dir: str | os.PathLike) -> tuple[Path, int] | None:
    found = []
    for p in glob.glob(os.path.join(str(run_dir), "model_*.pt")):
        m = CHECKPOINT_RE.search(p)
        if m:
            found.append((int(m.group(1)), Path(p)))
    if not found:
        return None
    it, path = max(found)
    return path, it


class CurveLogger(Logger):
    """rsl-rl's Logger, plus one plain dict per iteration in ``self.curves`` (for run.mcap)."""

    curves: list[dict]
    sources: list  # callables returning dicts merged into each row (and TensorBoard's Perf/)
    deadline: float | None = None  # time.time() after which learning stops (agent.max_minutes)

    def _out_of_time(self) -> bool:
        # Under torchrun every rank must stop after the same iteration (the update is collective):
        # rank 0's clock decides, broadcast as a flag.
        if self.deadline is None:
            return False
        late = time.time() >= self.deadline
        if self.gpu_world_size > 1:
            import torch.distributed as dist

            flag = torch.tensor([float(late)], device=self.device)
            dist.broadcast(flag, src=0)
            late = bool(flag.item())
        return late

    def log(self, it, start_it, total_it, collect_time, learn_time, loss_dict, learning_rate, action_std,
            rnd_weight, print_minimal=False, width=80, pad=40) -> None:
        row = {"iteration": int(it), "wall_time": time.time(),   # run.mcap's log time for the row
               "agent_steps": int((it + 1) * self.cfg["num_steps_per_env"] * self.num_envs * self.gpu_world_size),
               "collect_s": float(collect_time), "learn_s": float(learn_time),
               # all ranks' transitions (as agent_steps): ranks wait for each other in every update
               "steps_per_s": float(self.cfg["num_steps_per_env"] * self.num_envs * self.gpu_world_size
                                    / max(collect_time + learn_time, 1e-9)),
               "learning_rate": float(learning_rate),
               "action_std": float(action_std.mean().item()),
               "loss": {k: float(v) for k, v in loss_dict.items()}}
        means: dict[str, float] = {}
        for key in dict.fromkeys(k for ep in self.ep_extras for k in ep):
            vals = [torch.as_tensor(ep[key], dtype=torch.float).reshape(-1).cpu() for ep in self.ep_extras if key in ep]
            if vals:
                means[key] = float(torch.cat(vals).mean().item())
        row["log"] = means
        row["success_rate"] = means.get("Episode/success", next(
            (v for k, v in means.items() if "success" in k.lower() and "reward" not in k.lower()), None))
        if self.rewbuffer:
            row["mean_return"] = float(sum(self.rewbuffer) / len(self.rewbuffer))
            row["mean_episode_length"] = float(sum(self.lenbuffer) / len(self.lenbuffer))
        for source in self.sources:
            row.update(source())
        self.curves.append(row)
        super().log(it, start_it, total_it, collect_time, learn_time, loss_dict, learning_rate, action_std,
                    rnd_weight, print_minimal, width, pad)
        if self.writer is not None:
            for key in ("env_steps_per_s", "pi_h_share", "pi_h_ms_per_step"):
                if row.get(key) is not None:
                    self.writer.add_scalar(f"Perf/{key}", row[key], it)
        if row.get("pi_h_share") is not None:
            print(f"[trackrl] env {row['env_steps_per_s']:.0f} world-steps/s; Π_h {row['pi_h_ms_per_step']:.2f} "
                  f"ms per step = {100 * row['pi_h_share']:.1f}% of env step time")
        if it + 1 < total_it and self._out_of_time():
            raise TimeBudgetReached(int(it))


class TrackrlRunner(OnPolicyRunner):
    """OnPolicyRunner with per-iteration curves and resumable RNG/curves in checkpoints."""

    def __init__(self, env: VecEnv, train_cfg: dict, log_dir: str | None = None, device: str = "cpu",
                 writer: bool = True) -> None:
        super().__init__(env, train_cfg, log_dir, device)
        self.is_writer = writer and self.gpu_global_rank == 0
        logger = CurveLogger(log_dir=log_dir, cfg=self.cfg, env_cfg=self.env.cfg, num_envs=self.env.num_envs,
                             is_distributed=self.is_distributed, gpu_world_size=self.gpu_world_size,
                             gpu_global_rank=self.gpu_global_rank, device=self.device)
        logger.curves, logger.sources = [], []
        # rsl-rl writes TensorBoard and checkpoints only while logger.writer exists: none off rank 0
        logger.disable_logs = logger.disable_logs or not self.is_writer
        self.logger = logger

    @property
    def curves(self) -> list[dict]:
        return self.logger.curves  # type: ignore[attr-defined]

    def save(self, path: str, infos: dict | None = None) -> None:
        if not self.is_writer:
            return
        infos = dict(infos or {})
        infos["curves"] = list(self.curves)
        infos["torch_rng"] = torch.get_rng_state()
        if torch.cuda.is_available() and str(self.device).startswith("cuda"):
            infos["cuda_rng"] = torch.cuda.get_rng_state(torch.device(self.device))
        super().save(path, infos)

    def resume(self, run_dir: str | os.PathLike) -> int:
        """Load the newest checkpoint in ``run_dir``; returns the first iteration still to run."""
        found = latest_checkpoint(run_dir)
        if found is None:
            raise ConfigError(f"resume=true but {run_dir} holds no checkpoint (model_<it>.pt); "
                              f"set hydra.run.dir to the folder of the run to continue, or resume=false")
        path, it = found
        try:
            infos = self.load(str(path), map_location=str(self.device)) or {}
        except (RuntimeError, KeyError) as e:
            raise TrackrlError(f"{path}: checkpoint does not fit this config ({type(e).__name__}: {e})") from e
        self.logger.curves[:] = [r for r in infos.get("curves", []) if r["iteration"] <= it]  # type: ignore[attr-defined]
        if "torch_rng" in infos and self.is_writer:
            torch.set_rng_state(infos["torch_rng"])
        if "cuda_rng" in infos and str(self.device).startswith("cuda") and self.is_writer:
            torch.cuda.set_rng_state(infos["cuda_rng"], torch.device(self.device))
        self.current_learning_iteration = it + 1
        print(f"[trackrl] resumed {path} (iteration {it}, learning rate {self.alg.learning_rate:.3g})")
        return it + 1


class InstrumentedEnv(VecEnv):
    """The env, unchanged for rsl-rl, plus tracking logs and step timing (see module docstring)."""

    def __init__(self, env, tracking=None, profile: bool = False, check_actions: bool = True) -> None:
        self._env = env
        self.tracking = tracking
        self.profile = profile
        self.check_actions = check_actions
        self.step_seconds = 0.0
        self.steps = 0
        self._cuda = str(env.device).startswith("cuda")
        self.step_hooks: list = []   # fn(env) after every step (the training videos record with one)

    def __getattr__(self, name):  # everything else (num_envs, cfg, keypoints, ...) is the env's
        return getattr(self._env, name)

    @property
    def episode_length_buf(self):
        return self._env.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value):
        self._env.episode_length_buf = value

    def get_observations(self):
        return self._env.get_observations()

    def _sync(self) -> None:
        if self._cuda:
            torch.cuda.synchronize()

    def step(self, actions):
        if self.check_actions and not bool(torch.isfinite(actions).all()):
            # rsl-rl's check_for_nan inspects only what the env returns; a diverged policy shows up
            # first here, as non-finite actions (e.g. a too high max_learning_rate for this robot).
            bad = (~torch.isfinite(actions)).any(dim=-1).sum().item()
            raise TrackrlError(f"the policy produced NaN/inf actions in {bad} of {actions.shape[0]} worlds: "
                               f"training diverged (try a lower agent.algorithm.max_learning_rate / robot.max_lr)")
        self._sync()
        start = time.perf_counter()
        obs, rewards, dones, extras = self._env.step(actions)
        self._sync()
        self.step_seconds += time.perf_counter() - start
        self.steps += 1
        if self.tracking is not None and self.tracking.log:
            extras.setdefault("log", {}).update(self.tracking.log)
        for hook in self.step_hooks:
            hook(rewards, dones)
        return obs, rewards, dones, extras

    def perf(self) -> dict:
        """Env-steps/s (world-steps) and Π_h's share of step time so far; resets the counters."""
        out = {"env_steps_per_s": self.steps * self.num_envs / self.step_seconds if self.step_seconds else None}
        if self.profile and self.tracking is not None and self.step_seconds:
            out["pi_h_share"] = self.tracking.predict_seconds / self.step_seconds
            out["pi_h_ms_per_step"] = 1000.0 * self.tracking.predict_seconds / max(self.steps, 1)
            self.tracking.predict_seconds = 0.0
        self.step_seconds, self.steps = 0.0, 0
        return out
