"""``train(cfg) -> RunResult``: stage 3 as a plain function (``python -m trackrl.run`` wraps it).

Order of work:

1. Validate the config (types, ranges, the Π_h that stage 2 would train fits the task) and plan the
   resume (:mod:`runners.resume`), before any expensive work.
2. Build the stage-3 pieces (:func:`runners.stage3.build_stage3`: Π_h from its artifact when the reward
   preset names it, found or built by stages 1-2, and its digest as the run's upstream; the env; rsl-rl's
   runner with TensorBoard logs and ``model_<it>.pt`` checkpoints in the run folder; the ``speed``
   group's options). The end-to-end benchmark builds the same pieces with it.
3. ``resume`` (``auto``: when they are this config's) loads the newest checkpoint there, and a run
   that already finished there is not trained again; learn up to ``agent.max_iterations``. A stop
   signal (:mod:`trackrl_core.preempt`) ends learning after the current iteration with a checkpoint.
4. Reset the worlds and roll the deterministic policy out for ``eval.steps`` steps (recorded:
   :mod:`runners.rollout`), export the actor to ONNX (with the observation layout, joint names and
   action scaling as metadata), write ``run.mcap`` (:mod:`runners.run_artifact`) in the run folder.

``video=true`` records ``video_length`` training steps every ``video_interval`` iterations
(:mod:`runners.training_video`): ``videos/iter_<it>.mp4`` and TensorBoard.

Under ``torchrun`` (:mod:`runners.distributed`): each rank runs all of this on ``cuda:LOCAL_RANK`` with
its own seed; rank 0 builds step 2's env first (building missing artifacts), and alone writes step 4's
files, TensorBoard and checkpoints; rsl-rl syncs parameters and gradients.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from omegaconf import DictConfig

from runners import distributed, launch, resume
from runners.distributed import RankInfo
from runners.export import export_actor_onnx, policy_metadata
from runners.rollout import rollout
from runners.run_artifact import write_run_artifact
from runners.runner import InstrumentedEnv, TimeBudgetReached, TrackrlRunner
from runners.stage3 import PI_H, build_stage3, check_predictor_config, needs_pi_h
from trackrl_core import atomic, preempt, run_lock
from trackrl_core.config_schema import STAGE3
from trackrl_core.devices import resolve_device
from trackrl_core.errors import TrackrlError
from trackrl_core.stage import setup_torch
from trackrl_core.validation import check_writable, validate


@dataclass
class RunResult:
    run_dir: Path
    artifact: Path | None            # None on torchrun ranks != 0 (rank 0 alone writes files)
    onnx: Path | None
    iterations: int                  # learning iterations completed in total (incl. before a resume)
    learning_rate: float
    curves: list[dict] = field(default_factory=list)
    eval: dict = field(default_factory=dict)
    resumed_from: int | None = None


def evaluate(runner: TrackrlRunner, env: InstrumentedEnv, pi_h, steps: int, worlds: int) -> tuple[dict, dict]:
    """Deterministic rollout from a reset of every world (:func:`runners.rollout.rollout`); the
    recorded arrays of the first ``worlds`` worlds and the summary (``pi_h``: the env's Π_h command)."""
    policy = runner.get_inference_policy(device=runner.device)
    return rollout(policy, env, pi_h, steps, worlds, runner.device)


def _final_checkpoint(runner: TrackrlRunner, run_dir: Path, iteration: int) -> None:
    """Checkpoint of an early stop, as rsl-rl's own at the end of ``learn`` (rank 0 alone writes)."""
    if runner.logger.writer is not None:
        runner.save(str(run_dir / f"model_{iteration}.pt"))
        runner.logger.stop_logging_writer()


def _finished(artifact: Path, run_dir: Path, rank: RankInfo) -> RunResult:
    """The result of a run that already finished in ``run_dir`` (resume=auto: not trained again)."""
    done = resume.finished_run(artifact)
    s = done["summary"]
    print(f"[trackrl] {run_dir} holds this run, finished ({s['iterations']} iterations): nothing to train")
    onnx = run_dir / str(s.get("onnx") or "policy.onnx")
    return RunResult(run_dir=run_dir, artifact=artifact if rank.is_writer else None,
                     onnx=onnx if rank.is_writer and onnx.exists() else None, iterations=int(s["iterations"]),
                     learning_rate=float(s["learning_rate"]), curves=done["curves"], eval=done["eval"] or {},
                     resumed_from=s.get("resumed_from"))


def with_kept_predictor(c: dict, run_dir: Path) -> dict:
    """``c`` with the Π_h command on the run folder's own ``predictor.mcap`` — a policy kept in models/
    (runners/best_model.py) carries the Π_h it was trained with, and continuing it against another
    (the stage-2 cache's for today's config) would change its reward — unless an artifact is given.
    The config the checkpoints record stays ``c``: a relaunch matches it as before."""
    kept = run_dir / "predictor.mcap"
    if not needs_pi_h(c["reward"]) or c["reward"]["commands"][PI_H].get("artifact") or not kept.is_file():
        return c
    print(f"[trackrl] Π_h: {kept} (the one this run was trained with, kept beside it)")
    reward = {**c["reward"], "commands": {**c["reward"]["commands"],
                                          PI_H: {**c["reward"]["commands"][PI_H], "artifact": str(kept)}}}
    return {**c, "reward": reward}


def _accept(run_dir: Path, rank: RankInfo) -> None:
    if rank.is_writer:
        resume.keep_record(run_dir)
        launch.accept(run_dir)


def train(cfg: DictConfig, run_dir: str | Path | None = None, rank: RankInfo | None = None) -> RunResult:
    """Stage 3 (see module docstring). ``run_dir``: the Hydra run folder (``cfg.run_dir`` if None);
    ``rank``: this process's torchrun rank (read from WORLD_SIZE/RANK/LOCAL_RANK if None). The run
    folder is locked while it runs (:mod:`trackrl_core.run_lock`: a second job there is refused)."""
    rank = rank or RankInfo.from_env()
    run_dir = Path(run_dir or cfg.get("run_dir") or "outputs/run/manual").absolute()
    try:
        with run_lock.hold(run_dir, enabled=rank.is_writer):
            return _train(cfg, run_dir, rank)
    except run_lock.RunFolderBusy:
        if rank.is_writer:   # a sweep job: Hydra rewrote the running job's record; put it back
            launch.undo_refused(run_dir, busy=True)
        raise


def _train(cfg: DictConfig, run_dir: Path, rank: RankInfo) -> RunResult:
    started = time.time()
    try:
        c = validate(cfg, STAGE3)   # types, ranges, NaN, writable artifacts_dir: before any work
        check_predictor_config(c)   # the Π_h that stage 2 would train fits the task: before training it
        check_writable(run_dir, "hydra.run.dir")
        device = resolve_device(str(c["device"]), rank)
        plan = resume.plan(c["resume"], run_dir, c)   # before any expensive work
    except TrackrlError:
        if rank.is_writer:   # the folder as the launch found it: a relaunch's record, or none (runners.launch)
            launch.undo_refused(run_dir)
        raise
    if rank.is_writer:
        atomic.sweep_stale(run_dir)   # the locked folder's temporary files are of killed writers
    if rank.distributed and device.startswith("cuda"):  # a bare "cuda" tensor is this rank's GPU, not GPU 0
        torch.cuda.set_device(device)
    setup_torch(device)
    if plan.finished is not None:
        _accept(run_dir, rank)
        return _finished(plan.finished, run_dir, rank)

    # the launch is accepted once its env is built and its checkpoint loaded: a refusal on the way (a bad
    # MJCF, a num_envs that does not fit, a bad predictor artifact, a checkpoint of other networks)
    # leaves the folder as the launch found it
    before = set(os.listdir(run_dir)) if rank.is_writer else set()
    start, resumed_from = 0, None
    try:
        b = build_stage3(with_kept_predictor(c, run_dir), run_dir, rank, device)
        b.runner.checkpoint_infos["config"] = c   # what resume=auto matches a relaunch against
        if plan.checkpoint:
            start = b.runner.resume(run_dir, plan.path, explain=lambda saved: resume.trained_with(c, saved))
            resumed_from = start - 1
    except TrackrlError:
        if rank.is_writer:
            launch.undo_refused(run_dir, added=set(os.listdir(run_dir)) - before)
        raise
    _accept(run_dir, rank)
    env, ienv, pi_h, runner, agent, upstream = b.env, b.ienv, b.pi_h, b.runner, b.agent, b.upstream
    total = int(agent["max_iterations"])
    iterations, stopped = max(total, start), None
    video = None
    if c["video"] and rank.is_writer:
        from runners.training_video import TrainingVideo

        video = TrainingVideo(ienv, pi_h, run_dir=run_dir, interval=int(c["video_interval"]),
                              length=int(c["video_length"]), steps_per_iteration=int(agent["num_steps_per_env"]),
                              start_iteration=start, render=c["render"], writer=lambda: runner.logger.writer)
        ienv.step_hooks.append(video)
    if agent["max_minutes"] is not None:  # wall-clock budget for the learning iterations
        runner.logger.deadline = time.time() + 60.0 * float(agent["max_minutes"])
    if total - start > 0:
        try:
            runner.learn(total - start, init_at_random_ep_len=bool(agent["init_at_random_ep_len"]) and start == 0)
        except TimeBudgetReached as e:  # a clean early end: final checkpoint as rsl-rl's own would be
            iterations, stopped = e.iteration + 1, f"agent.max_minutes={agent['max_minutes']}"
            _final_checkpoint(runner, run_dir, e.iteration)
            print(f"[trackrl] stopped after iteration {e.iteration} ({iterations} of {total}): {stopped}")
        except preempt.StopRequested as e:  # a stop signal: checkpoint, no run.mcap; the relaunch resumes
            _final_checkpoint(runner, run_dir, e.iteration)
            distributed.shutdown()
            raise
        except RuntimeError as e:  # torch refuses e.g. a NaN std: say why if the networks diverged
            bad = [n for n, p in runner.alg.get_policy().named_parameters() if not torch.isfinite(p).all()]
            if bad:
                raise TrackrlError(f"PPO stopped at iteration {runner.current_learning_iteration}: actor "
                                   f"parameters {bad[:3]} are non-finite (training diverged; try a lower "
                                   f"agent.algorithm.max_learning_rate / robot.max_lr) [{e}]") from e
            raise
    distributed.shutdown()  # every rank at once (NCCL's teardown is collective); no collectives follow
    if not rank.is_writer:  # rank 0 evaluates and writes the run's files
        if callable(getattr(env, "close", None)):
            env.close()
        return RunResult(run_dir=run_dir, artifact=None, onnx=None, iterations=iterations,
                         learning_rate=float(runner.alg.learning_rate), curves=list(runner.curves),
                         resumed_from=resumed_from)

    if video is not None:   # a clip cut short by the end of training is still written
        ienv.step_hooks.remove(video)
        video.flush()
    ev = c["eval"]
    arrays, eval_summary = (None, None)
    if int(ev["steps"]) > 0:
        arrays, eval_summary = evaluate(runner, ienv, pi_h, int(ev["steps"]), int(ev["worlds"]))
    actor = runner.alg.get_policy()
    metadata = policy_metadata(env, runner.cfg["obs_groups"]["actor"])
    onnx_path = export_actor_onnx(actor, run_dir / "policy.onnx", metadata=metadata)
    actor_blob = {"state_dict": {k: v.detach().cpu() for k, v in actor.state_dict().items()},
                  "obs_groups": runner.cfg["obs_groups"]["actor"], "num_actions": int(env.num_actions),
                  "class_name": agent["actor"]["class_name"], "config": agent["actor"]}
    summary = {"iterations": iterations, "learning_rate": float(runner.alg.learning_rate),
               "agent_steps": iterations * int(agent["num_steps_per_env"]) * env.num_envs * rank.world_size,
               "world_size": rank.world_size,
               "wall_s": time.time() - started, "run_dir": str(run_dir), "onnx": onnx_path.name,
               "resumed_from": resumed_from, "stopped_early": stopped, "device": device,
               "predictor_artifact": None if b.predictor is None else str(b.predictor.path),
               "videos": [str(p.relative_to(run_dir)) for p in (video.written if video else [])],
               "policy": metadata}
    config = c
    artifact = write_run_artifact(run_dir / "run.mcap", config=config, upstream=upstream, curves=runner.curves,
                                  summary=summary, eval_arrays=arrays, eval_summary=eval_summary,
                                  actor_blob=actor_blob, onnx_path=onnx_path, scene_model=env.mj_model)
    close = getattr(env, "close", None)
    if callable(close):
        close()
    return RunResult(run_dir=run_dir, artifact=artifact, onnx=onnx_path, iterations=iterations,
                     learning_rate=float(runner.alg.learning_rate), curves=list(runner.curves),
                     eval=eval_summary or {}, resumed_from=resumed_from)
