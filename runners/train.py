"""``train(cfg) -> RunResult``: stage 3 as a plain function (``python -m trackrl.run`` wraps it).

Order of work:

1. If the reward has the tracking term, find (or build: stages 1-2) the predictor artifact from the
   ``source``/``preprocess``/``predictor`` groups (the same cache keys as stages 1-2), load Π_h from it
   once and hand it to the term (:func:`tracking_args`); its digest becomes the run's upstream.
2. Build the env (``envs.env``) on ``device``; wrap it in :class:`~runners.runner.InstrumentedEnv`.
3. Build :class:`~runners.runner.TrackrlRunner` (rsl-rl OnPolicyRunner + PPO with the per-robot lr
   cap) with TensorBoard logs and ``model_<it>.pt`` checkpoints in the run folder; ``resume``
   (:mod:`runners.resume`; ``auto``: when they are this config's) loads the newest checkpoint there,
   and a run that already finished there is not trained again; learn up to ``agent.max_iterations``.
   A stop signal (:mod:`trackrl.core.preempt`) ends learning after the current iteration with a checkpoint.
   Steps 1-3 are :func:`build_stage3` (the end-to-end benchmark builds the same pieces with it); the
   ``speed`` group picks the host-sync policy of the step loop, Π_h's CUDA graph / side stream and
   the PPO update's fused optimiser, torch.compile and PointNet options (:mod:`runners.speed`).
4. Reset the worlds and roll the deterministic policy out for ``eval.steps`` steps (recorded:
   :mod:`runners.rollout`), export the actor to ONNX (with the observation layout, joint names and
   action scaling as metadata), write ``run.mcap`` (:mod:`runners.run_artifact`) in the run folder.

``video=true`` records ``video_length`` training steps every ``video_interval`` iterations
(:mod:`runners.training_video`): ``videos/iter_<it>.mp4`` and TensorBoard.

Under ``torchrun`` (:mod:`runners.distributed`): each rank runs all of this on ``cuda:LOCAL_RANK`` with
its own seed; rank 0 does steps 1-2 first (building missing artifacts), and alone writes step 4's
files, TensorBoard and checkpoints; rsl-rl syncs parameters and gradients.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig

from runners import distributed, launch, resume
from runners.distributed import RankInfo, rank_seed, writer_first
from runners.export import export_actor_onnx, policy_metadata
from runners.rollout import rollout
from runners.run_artifact import write_run_artifact
from runners.runner import InstrumentedEnv, TimeBudgetReached, TrackrlRunner, train_cfg_from
from runners.speed import apply_speed
from runners.tracking import TRACK_FUNC, TrackingReward
from trackrl.core import atomic, preempt, run_lock
from trackrl.core.artifacts import Artifact
from trackrl.core.config_schema import STAGE3
from trackrl.core.devices import resolve_device
from trackrl.core.errors import ConfigError, TrackrlError
from trackrl.predictor import SCHEMA_VERSION as PREDICTOR_SCHEMA_VERSION, STAGE as PREDICTOR_STAGE
from trackrl.predictor import load_predictor, predictor_artifact
from trackrl.core.objects import NUM_LABELS
from trackrl.core.stage import setup_torch
from trackrl.core.validation import check_writable, validate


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


ENV_KEYS = ("task", "robot", "sim", "num_envs", "device", "seed", "episode_length")


def tracking_terms(reward: dict) -> list[tuple[str, str]]:
    """(group, name) of every tracking term of a reward preset (``task_terms`` and ``terms``)."""
    return [(group, name) for group in ("terms", "task_terms") for name, term in (reward.get(group) or {}).items()
            if isinstance(term, dict) and term.get("func") == TRACK_FUNC]


def env_reward_cfg(reward: dict) -> dict:
    """The env's reward preset from ours/dense/task: ``task_weight`` (λ) folded into the task terms'
    weights (the env's RewardManager knows only per-term weights)."""
    reward = copy.deepcopy(reward)
    lam = float(reward.pop("task_weight", 1.0))
    for term in (reward.get("task_terms") or {}).values():
        term["weight"] = float(term["weight"]) * lam
    return reward


def build_env(c: dict, reward: dict, device: str, term_args: dict | None = None):
    """TrackEnv (envs/env.py) from the run config's env keys, the prepared reward preset and the
    reward terms' constructor arguments from outside the config (:func:`tracking_args`)."""
    from envs.env import TrackEnv

    env_cfg = {k: copy.deepcopy(c[k]) for k in ENV_KEYS if k in c}
    env_cfg["device"], env_cfg["reward"] = device, reward
    return TrackEnv(env_cfg, term_args=term_args)


def find_tracking_term(env) -> TrackingReward | None:
    """The TrackingReward instance inside the env's reward manager (None for reward=task/dense)."""
    for term, _params in getattr(env.rewards, "terms", []):
        if isinstance(term, TrackingReward):
            return term
    return None


def predictor_of(c: dict, reward: dict) -> Artifact | None:
    """The stage-2 artifact of the reward's tracking terms (None without one): the file a term's
    ``params.artifact`` names, else the cache's for the run's source/preprocess/predictor groups
    (trained now, with stage 1 if that is missing too)."""
    found = tracking_terms(reward)
    if not found:
        return None
    given = {(reward[g][n].get("params") or {}).get("artifact") for g, n in found} - {None, ""}
    if len(given) > 1:
        raise ConfigError(f"reward: tracking terms name different predictor artifacts {sorted(given)}")
    if given:  # an explicit artifact path wins over the cache lookup
        return Artifact(Path(given.pop()), stage=PREDICTOR_STAGE, schema_version=PREDICTOR_SCHEMA_VERSION)
    # the run's `resume` is about its own checkpoints; stage 2 always continues its own
    return predictor_artifact({**c, "resume": True})


def check_predictor_config(c: dict) -> None:
    """Refuse, before stage 2 trains it, a Π_h config that cannot serve the task: its label vocabulary
    must be the task's (:data:`trackrl.core.objects.NUM_LABELS`), its cloud size the task's ``num_points``
    and its object slots at least the task's objects (:func:`runners.tracking.check_predictor_fits`
    checks a trained one the same way)."""
    found = tracking_terms(c["reward"])
    if not found or any((c["reward"][g][n].get("params") or {}).get("artifact") for g, n in found):
        return   # no tracking term, or an explicit artifact: checked when the term loads it
    model = c["predictor"]["model"]
    bad = []
    if int(model["vocab"]) != NUM_LABELS:
        bad.append(f"predictor.model.vocab={model['vocab']}: the task's labels are 0..{NUM_LABELS - 1} "
                   f"(expected {NUM_LABELS})")
    if int(model["num_points"]) != int(c["task"]["num_points"]):
        bad.append(f"predictor.model.num_points={model['num_points']}: the task's clouds have "
                   f"task.num_points={c['task']['num_points']} points")
    from envs.tasks.registry import make_task   # the task's object count is its code's (num_objects)

    objects = make_task(copy.deepcopy(c["task"])).num_objects
    if int(model["max_objects"]) < objects:
        bad.append(f"predictor.model.max_objects={model['max_objects']}: task={c['task']['name']} has "
                   f"{objects} objects")
    if bad:
        raise ConfigError("predictor does not fit the task: " + "; ".join(bad))


def tracking_args(c: dict, artifact: Artifact | None, pi_h) -> dict:
    """The tracking term's constructor arguments from outside the reward preset: Π_h, loaded once,
    and the run's ``profile`` and ``speed`` switches ({} without a tracking term)."""
    if pi_h is None:
        return {}
    speed = c["speed"]
    return {TRACK_FUNC: {"predictor": pi_h, "artifact": str(artifact.path), "profile": bool(c["profile"]),
                         "cuda_graph": bool(speed["pi_h_graph"]), "prefetch": bool(speed["pi_h_prefetch"]),
                         "check_labels": bool(speed["per_step_checks"])}}


def evaluate(runner: TrackrlRunner, env: InstrumentedEnv, tracking: TrackingReward | None, steps: int,
             worlds: int) -> tuple[dict, dict]:
    """Deterministic rollout from a reset of every world (:func:`runners.rollout.rollout`); the
    recorded arrays of the first ``worlds`` worlds and the summary."""
    policy = runner.get_inference_policy(device=runner.device)
    return rollout(policy, env, tracking, steps, worlds, runner.device)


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


@dataclass
class Stage3:
    """What :func:`build_stage3` builds (``benchmarks/e2e_speed.py`` times these same pieces)."""
    env: object                      # envs.env.TrackEnv
    ienv: InstrumentedEnv
    tracking: TrackingReward | None
    runner: TrackrlRunner
    agent: dict                      # the agent group, with a baseline preset's algorithm merged in
    reward: dict                     # the env's reward preset (λ folded in)
    upstream: dict
    predictor: Artifact | None       # the stage-2 artifact of the tracking term


def build_stage3(c: dict, run_dir: Path, rank: RankInfo, device: str) -> Stage3:
    """Steps 1-3 of the module docstring for the resolved run config ``c`` on ``device``."""
    reward = env_reward_cfg(c["reward"])
    # ranks != 0 enter after rank 0 found/built stages 1-2 and its env: they only read the cache
    c_dev = {**c, "device": device, **({} if rank.is_writer else {"force": False})}
    with writer_first(rank, "upstream"):
        predictor = predictor_of(c_dev, reward)
        upstream = {} if predictor is None else {"predictor": predictor.digest}
        # seeded after stages 1-2 (which draw random numbers only when they must train); per rank
        seed = rank_seed(int(c["seed"]), rank)
        torch.manual_seed(seed)
        np.random.seed(seed)
        # Π_h is built once, here, after the seed (its module's initial weights draw from torch's
        # generator before the artifact's replace them), and handed to the tracking term
        pi_h = None if predictor is None else load_predictor(predictor, device)
        env = build_env({**c, "seed": seed}, reward, device, tracking_args(c, predictor, pi_h))
    tracking = find_tracking_term(env)
    if upstream and tracking is None:
        raise TrackrlError("reward has a tracking term but the env's reward manager holds no TrackingReward")
    agent = c["agent"]
    if c["reward"].get("algorithm"):  # a baseline preset brings its PPO subclass (conf/reward/amp.yaml, dapg.yaml)
        agent = {**agent, "algorithm": {**agent["algorithm"], **c["reward"]["algorithm"]}}
    agent = apply_speed(agent, c["speed"])
    per_step = bool(c["speed"]["per_step_checks"])
    nan_checks = bool(agent["check_for_nan"])
    # without per-step checks the env wrapper checks rsl-rl's NaN conditions once per rollout instead
    ienv = InstrumentedEnv(env, tracking, profile=bool(c["profile"]), check_actions=nan_checks,
                           check_outputs=nan_checks and not per_step,
                           check_every=1 if per_step else int(agent["num_steps_per_env"]))
    train_cfg = train_cfg_from(agent, env.num_envs)
    train_cfg["check_for_nan"] = nan_checks and per_step
    with distributed.shared_init(rank, int(c["seed"])):   # identical networks on every rank
        try:
            runner = TrackrlRunner(ienv, train_cfg, log_dir=str(run_dir), device=device, writer=rank.is_writer)
        except (ValueError, KeyError, ImportError, AttributeError, TypeError) as e:
            # rsl-rl's own checks (an observation group the env lacks, an unknown class): one line
            raise ConfigError(f"agent: rsl-rl refused the runner config ({type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else e!r})") from None
    runner.logger.defer_episodes = not per_step
    upstream.update(getattr(runner.alg, "upstream", {}))  # e.g. the demos' retargeted.mcap digest
    runner.logger.sources.append(ienv.perf)
    return Stage3(env, ienv, tracking, runner, agent, reward, upstream, predictor)


def train(cfg: DictConfig, run_dir: str | Path | None = None, rank: RankInfo | None = None) -> RunResult:
    """Stage 3 (see module docstring). ``run_dir``: the Hydra run folder (``cfg.run_dir`` if None);
    ``rank``: this process's torchrun rank (read from WORLD_SIZE/RANK/LOCAL_RANK if None). The run
    folder is locked while it runs (:mod:`trackrl.core.run_lock`: a second job there is refused)."""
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
        resume.keep_record(run_dir)
        launch.accept(run_dir)
    if rank.distributed and device.startswith("cuda"):  # a bare "cuda" tensor is this rank's GPU, not GPU 0
        torch.cuda.set_device(device)
    setup_torch(device)
    if plan.finished is not None:
        return _finished(plan.finished, run_dir, rank)

    b = build_stage3(c, run_dir, rank, device)
    env, ienv, tracking, runner, agent, upstream = b.env, b.ienv, b.tracking, b.runner, b.agent, b.upstream
    runner.checkpoint_infos["config"] = c   # what resume=auto matches a relaunch against
    start, resumed_from = 0, None
    if plan.checkpoint:
        start = runner.resume(run_dir, plan.path)
        resumed_from = start - 1
    total = int(agent["max_iterations"])
    iterations, stopped = max(total, start), None
    video = None
    if c["video"] and rank.is_writer:
        from runners.training_video import TrainingVideo

        video = TrainingVideo(ienv, tracking, run_dir=run_dir, interval=int(c["video_interval"]),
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
        arrays, eval_summary = evaluate(runner, ienv, tracking, int(ev["steps"]), int(ev["worlds"]))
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
