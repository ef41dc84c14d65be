"""Stage 3: rsl-rl's OnPolicyRunner built from the Hydra config, with resume and training curves.

Pieces (all rsl-rl mechanisms, no fork of PPO or of the runner loop):

* :func:`train_cfg_from` turns the ``agent`` group into the dict rsl-rl wants (``OmegaConf.to_container``
  first: the runner mutates it), deriving ``num_mini_batches`` from ``minibatch_size`` and the batch.
* :class:`TrackrlRunner` (an ``OnPolicyRunner`` subclass) records one row of training curves per
  iteration (through :class:`CurveLogger`, an rsl-rl ``Logger`` subclass) and stores the curves and the
  torch RNG state in each checkpoint's ``infos``, so a resumed run continues both.
* :class:`InstrumentedEnv` wraps the env (still an rsl-rl ``VecEnv``): it measures end-to-end
  env-steps/s and, with ``profile=true``, the share of step time spent in Π_h, and checks for NaNs.

Resume (``resume=true``, or ``auto`` when they are this config's: :mod:`runners.resume`) loads the
newest loadable ``model_<it>.pt`` in the run folder (written atomically; actor, critic with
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

from trackrl_core import atomic, preempt
from trackrl_core.errors import ConfigError, TrackrlError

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


def checkpoints(run_dir: str | os.PathLike) -> list[tuple[Path, int]]:
    """Every ``model_<it>.pt`` of ``run_dir``, newest (highest iteration) first."""
    found = []
    for p in glob.glob(os.path.join(str(run_dir), "model_*.pt")):
        m = CHECKPOINT_RE.search(p)
        if m:
            found.append((int(m.group(1)), Path(p)))
    return [(path, it) for it, path in sorted(found, reverse=True)]


def latest_checkpoint(run_dir: str | os.PathLike) -> tuple[Path, int] | None:
    found = checkpoints(run_dir)
    return found[0] if found else None


def read_checkpoint(path: Path) -> dict:
    """A checkpoint's saved dict; an unreadable file (truncated, corrupt, not rsl-rl's) raises."""
    saved = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(saved, dict) or "iter" not in saved:
        raise ValueError("not an rsl-rl checkpoint (no 'iter')")
    return saved


RESUME_ADVICE = "remove them or resume=false to start over in this folder"


def newest_loadable_checkpoint(run_dir: str | os.PathLike, log=print,
                               advice: str = RESUME_ADVICE) -> tuple[Path, int, dict] | None:
    """(path, iteration, saved dict) of the newest checkpoint that loads, walking newest to oldest with a
    warning naming each one skipped; None if there is none. A folder whose checkpoints all fail to load
    is refused (starting over would overwrite them), with ``advice``: what the calling command takes."""
    found = checkpoints(run_dir)
    skipped = []
    for path, it in found:
        try:
            return path, it, read_checkpoint(path)
        except Exception as e:   # a torn or corrupt file: the one before it
            skipped.append(path.name)
            log(f"[trackrl] warning: skipping unreadable checkpoint {path} ({type(e).__name__}: "
                f"{str(e).splitlines()[0] if str(e) else ''})")
    if skipped:
        raise TrackrlError(f"{run_dir}: none of its checkpoints loads ({', '.join(skipped)}); {advice}")
    return None


class CurveLogger(Logger):
    """rsl-rl's Logger, plus one plain dict per iteration in ``self.curves`` (for run.mcap)."""

    curves: list[dict]
    sources: list  # callables returning dicts merged into each row (and TensorBoard's Perf/)
    deadline: float | None = None  # time.time() after which learning stops (agent.max_minutes)
    # True: keep ended episodes' returns/lengths on the device and move them to rewbuffer/lenbuffer in
    # log() (one transfer per iteration instead of rsl-rl's nonzero + .cpu() every control step)
    defer_episodes: bool = False
    _ended: list | None = None
    # the reward the algorithm added to the env's in this step (AMP's style reward, runners/amp.py) or
    # None: the returns logged are those PPO learns from (TrackrlRunner points this at its algorithm)
    added_rewards = staticmethod(lambda: None)

    def process_env_step(self, rewards, dones, extras, intrinsic_rewards=None) -> None:
        added = self.added_rewards()
        if added is not None:
            rewards = rewards + added
        if not self.defer_episodes or self.writer is None or intrinsic_rewards is not None:
            return super().process_env_step(rewards, dones, extras, intrinsic_rewards)
        # rsl-rl's bookkeeping, with the per-step transfer of ended episodes deferred to log()
        if "episode" in extras:
            self.ep_extras.append(extras["episode"])
        elif "log" in extras:
            self.ep_extras.append(extras["log"])
        self.cur_reward_sum += rewards
        self.cur_episode_length += 1
        ended = dones > 0
        self._ended = self._ended or []
        self._ended.append((ended, self.cur_reward_sum.clone(), self.cur_episode_length.clone()))
        self.cur_reward_sum.masked_fill_(ended, 0)
        self.cur_episode_length.masked_fill_(ended, 0)

    def _flush_ended(self) -> None:
        """Ended episodes, in rsl-rl's order (step, then world index), into rewbuffer/lenbuffer."""
        if self._ended:
            ended = torch.stack([e for e, _, _ in self._ended])
            self.rewbuffer.extend(torch.stack([r for _, r, _ in self._ended])[ended].cpu().tolist())
            self.lenbuffer.extend(torch.stack([n for _, _, n in self._ended])[ended].cpu().tolist())
            self._ended.clear()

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
        self._flush_ended()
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
        if it + 1 < total_it:  # a stop signal (trackrl_core.preempt) after the last iteration changes nothing
            preempt.check("iteration", int(it), self.gpu_world_size, self.device)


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
        logger.added_rewards = lambda: getattr(self.alg, "added_rewards", None)
        # rsl-rl writes TensorBoard and checkpoints only while logger.writer exists: none off rank 0
        logger.disable_logs = logger.disable_logs or not self.is_writer
        self.logger = logger
        self.checkpoint_infos: dict = {}  # stored in every checkpoint's infos (e.g. the run config)

    @property
    def curves(self) -> list[dict]:
        return self.logger.curves  # type: ignore[attr-defined]

    def save(self, path: str, infos: dict | None = None) -> None:
        if not self.is_writer:
            return
        infos = {**self.checkpoint_infos, **(infos or {})}
        infos["curves"] = list(self.curves)
        infos["torch_rng"] = torch.get_rng_state()
        if torch.cuda.is_available() and str(self.device).startswith("cuda"):
            infos["cuda_rng"] = torch.cuda.get_rng_state(torch.device(self.device))
        if hasattr(self.env, "resume_state"):
            infos["env_state"] = self.env.resume_state()
        # rsl-rl's save, written to a temporary name and renamed (trackrl_core.atomic): a job killed mid-write
        # (a scheduler's SIGKILL after its grace time) leaves the previous checkpoint as the newest
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        saved["infos"] = infos
        atomic.write_bytes(path, atomic.torch_bytes(saved))
        self.logger.save_model(path, self.current_learning_iteration)

    def resume(self, run_dir: str | os.PathLike, checkpoint: Path | None = None, explain=None) -> int:
        """Load ``checkpoint`` (default: the newest loadable one in ``run_dir``); returns the first
        iteration still to run. ``explain(saved checkpoint) -> str`` is appended to the refusal of a
        checkpoint that does not fit (:func:`runners.resume.trained_with`: what its config changed)."""
        found = newest_loadable_checkpoint(run_dir) if checkpoint is None else (checkpoint, None, None)
        if found is None:
            raise ConfigError(f"resume=true but {run_dir} holds no checkpoint (model_<it>.pt); "
                              f"set hydra.run.dir to the folder of the run to continue, or resume=false")
        path = Path(found[0])
        it = found[1] if found[1] is not None else int(CHECKPOINT_RE.search(path.name).group(1))
        # a kept best model (runners/best_model.py) carries no optimiser state: Adam restarts
        saved = found[2] if found[2] is not None else read_checkpoint(path)
        load_cfg = None if "optimizer_state_dict" in saved else {"actor": True, "critic": True, "iteration": True}
        if load_cfg is not None:
            print(f"[trackrl] {path} holds no optimiser state: the optimiser starts afresh")
        try:
            infos = self.load(str(path), load_cfg=load_cfg, map_location=str(self.device)) or {}
        except (RuntimeError, KeyError) as e:
            raise TrackrlError(f"{path}: checkpoint does not fit this config{explain(saved) if explain else ''} "
                               f"({type(e).__name__}: {str(e).splitlines()[0][:200]})") from e
        self.logger.curves[:] = [r for r in infos.get("curves", []) if r["iteration"] <= it]  # type: ignore[attr-defined]
        if self.is_writer:   # other ranks keep their own rank-seeded streams (module docstring)
            restore_rng_states(infos, self.device, self.env)
            if "env_state" in infos:
                self.env.reset_all()   # the worlds restart from resets drawn by the restored generator
        self.current_learning_iteration = it + 1
        print(f"[trackrl] resumed {path} (iteration {it}, learning rate {self.alg.learning_rate:.3g})")
        return it + 1


def restore_rng_states(infos: dict, device, env=None) -> None:
    """Restore a checkpoint's RNG states (torch's CPU generator, the run device's CUDA generator) and,
    given ``env``, its resume state (the reset generator; ``TrackEnv.restore_resume_state``).

    The checkpoint was loaded with ``map_location`` = the run's device, which moves every tensor in
    it, these CPU byte tensors too, onto that device; generator states are always set from the CPU."""
    cpu = lambda t: t.to("cpu", torch.uint8)  # noqa: E731
    if "torch_rng" in infos:
        torch.set_rng_state(cpu(infos["torch_rng"]))
    if "cuda_rng" in infos and str(device).startswith("cuda"):
        torch.cuda.set_rng_state(cpu(infos["cuda_rng"]), torch.device(device))
    if env is not None and "env_state" in infos and hasattr(env, "restore_resume_state"):
        env.restore_resume_state(infos["env_state"])


class InstrumentedEnv(VecEnv):
    """The env, unchanged for rsl-rl, plus step timing and NaN checks (``pi_h``: the env's Π_h command,
    :class:`envs.commands.PredictedKeypoints`, whose decode time ``profile`` reports).

    ``check_every`` steps between the host-side reads of the NaN checks. 1 (the default): the actions
    are checked before every env step and the step is timed with CUDA-synchronised timers — host syncs
    every control step. The rollout length (what :func:`runners.stage3.build_stage3` passes unless
    ``speed.per_step_checks``): the flags accumulate on the device (non-finite actions per world,
    and with ``check_outputs`` non-finite observations/rewards per group, the check rsl-rl's loop
    would make with a sync per step) and are read once per rollout, before its last env step, so a
    diverged policy still stops before the PPO update (its NaN actions were zeroed by the env);
    the step is timed with CUDA events (read by :meth:`perf`, once per iteration) unless ``profile``.
    """

    def __init__(self, env, pi_h=None, profile: bool = False, check_actions: bool = True,
                 check_outputs: bool = False, check_every: int = 1) -> None:
        self._env = env
        self.pi_h = pi_h
        self.profile = profile
        self.check_actions, self.check_outputs = check_actions, check_outputs
        self.check_every = max(1, int(check_every))
        self.step_seconds = 0.0
        self.steps = 0
        self._cuda = str(env.device).startswith("cuda")
        self._events: list = []           # (start, end) CUDA events of the steps since perf()
        self._unchecked = 0               # steps whose flags were not read yet
        self._bad_actions = torch.zeros(env.num_envs, dtype=torch.bool, device=env.device)
        self._bad_outputs: dict[str, torch.Tensor] = {}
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

    def _read_checks(self) -> None:
        """The one host sync of the checks: raise if any flag accumulated since the last read is set."""
        steps, self._unchecked = self._unchecked, 0
        during = "" if self.check_every == 1 else f" (during the last {steps} control steps)"
        flags = torch.stack([self._bad_actions.sum(), *self._bad_outputs.values()]).tolist()
        bad = int(flags[0])
        if bad:
            # rsl-rl's check_for_nan inspects only what the env returns; a diverged policy shows up
            # first here, as non-finite actions (e.g. a too high max_learning_rate for this robot).
            raise TrackrlError(f"the policy produced NaN/inf actions in {bad} of {self.num_envs} worlds{during}: "
                               f"training diverged (try a lower agent.algorithm.max_learning_rate / robot.max_lr)")
        for group, flag in zip(self._bad_outputs, flags[1:]):
            if flag:
                raise TrackrlError(f"the env returned non-finite {group}{during}: a bug in the env's "
                                   f"step/reset (observations are NaN-scrubbed, rewards of bad worlds zeroed)")

    def step(self, actions):
        if self.check_actions:
            self._bad_actions |= ~torch.isfinite(actions).all(dim=-1)
        self._unchecked += 1
        if self._unchecked >= self.check_every:
            self._read_checks()
        timed_by_sync = self.profile or self.check_every == 1 or not self._cuda
        if timed_by_sync:
            self._sync()
            start = time.perf_counter()
        else:
            start = torch.cuda.Event(enable_timing=True)
            start.record()
        obs, rewards, dones, extras = self._env.step(actions)
        if timed_by_sync:
            self._sync()
            self.step_seconds += time.perf_counter() - start
        else:
            end = torch.cuda.Event(enable_timing=True)
            end.record()
            self._events.append((start, end))
        self.steps += 1
        if self.check_outputs:
            for group, value in [*obs.items(), ("rewards", rewards)]:
                flag = ~torch.isfinite(value).all()
                self._bad_outputs[group] = self._bad_outputs[group] | flag if group in self._bad_outputs else flag
        for hook in self.step_hooks:
            hook(rewards, dones)
        return obs, rewards, dones, extras

    def perf(self) -> dict:
        """Env-steps/s (world-steps) and Π_h's share of step time so far; resets the counters."""
        if self._events:   # one host sync per iteration: the last event has completed
            self._events[-1][1].synchronize()
            self.step_seconds += sum(a.elapsed_time(b) for a, b in self._events) / 1000.0
            self._events.clear()
        out = {"env_steps_per_s": self.steps * self.num_envs / self.step_seconds if self.step_seconds else None}
        if self.profile and self.pi_h is not None and self.step_seconds:
            out["pi_h_share"] = self.pi_h.predict_seconds / self.step_seconds
            out["pi_h_ms_per_step"] = 1000.0 * self.pi_h.predict_seconds / max(self.steps, 1)
            self.pi_h.predict_seconds = 0.0
        self.step_seconds, self.steps = 0.0, 0
        return out
