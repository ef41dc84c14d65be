"""The stage-3 assembly: TrackEnv, Π_h, the env wrapper and rsl-rl's runner, built from one run config.

Used by ``runners/train.py`` (training), ``runners/play.py`` (watching a policy: :func:`build_env`) and
``benchmarks/e2e_speed.py`` (timing the same pieces: :func:`build_stage3`).

1. Π_h. A reward preset that needs it says so with ``reward.commands.pi_h: {artifact, dtype}``
   (conf/reward/ours.yaml). The assembly finds the stage-2 artifact (:func:`predictor_of`: the file
   ``artifact`` names, else the cache's for the run's ``source``/``preprocess``/``predictor`` groups,
   trained now with stage 1 if missing), loads Π_h once and hands the env the command that decodes it
   incrementally (:func:`pi_h_command`: an :class:`envs.commands.PredictedKeypoints` over a
   :class:`predictor.FusedDecoder`, or the ring decoder :class:`predictor.IncrementalPredictor` with
   ``speed.pi_h_decoder=ring``, for the env's worlds and object slots, with the ``speed`` group's
   CUDA-graph / compile / attention / prefetch / label-check switches and ``profile``). Its digest
   becomes the run's upstream.
2. The env: ``TrackEnv`` reads its keys (conf/env.yaml's: task, robot, sim, reward, num_envs, device,
   seed, episode_length) from the run config itself, which composes conf/env.yaml; wrapped in
   :class:`~runners.runner.InstrumentedEnv` (NaN checks, timing).
3. The runner: :class:`~runners.runner.TrackrlRunner` (rsl-rl OnPolicyRunner + PPO with the per-robot
   lr cap) on the ``agent`` group, with a baseline preset's ``reward.algorithm`` merged over
   ``agent.algorithm`` (AMP's discriminator and style reward, DAPG's demos) and the ``speed`` group's
   PPO-update options (:mod:`runners.speed`).

Seeding: after stages 1-2 (which draw random numbers only when they must train), per torchrun rank;
Π_h's module is built after the seed (its initial weights draw from torch's generator before the
artifact's replace them), as it always was.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from runners import distributed
from runners.distributed import RankInfo, rank_seed, writer_first
from runners.runner import InstrumentedEnv, TrackrlRunner, train_cfg_from
from runners.speed import apply_speed
from trackrl_core.artifacts import Artifact
from trackrl_core.errors import ConfigError
from trackrl_core.objects import NUM_LABELS
from predictor import SCHEMA_VERSION as PREDICTOR_SCHEMA_VERSION, STAGE as PREDICTOR_STAGE
from predictor import FusedDecoder, IncrementalPredictor, load_predictor, predictor_artifact

PI_H = "pi_h"   # the command of Π_h's prediction (reward.commands.pi_h; envs.rewards:track reads it)
DTYPES = ("float32", "bfloat16")
DECODERS = ("fused", "ring")   # speed.pi_h_decoder: predictor.FusedDecoder | predictor.IncrementalPredictor


def needs_pi_h(reward: dict) -> bool:
    """Whether the reward preset names the Π_h command (``reward.commands.pi_h``)."""
    return PI_H in (reward.get("commands") or {})


def predictor_of(c: dict) -> Artifact | None:
    """The stage-2 artifact of the preset's Π_h command (None without one): the file
    ``reward.commands.pi_h.artifact`` names, else the cache's for the run's source/preprocess/predictor
    groups (trained now, with stage 1 if that is missing too)."""
    if not needs_pi_h(c["reward"]):
        return None
    given = c["reward"]["commands"][PI_H].get("artifact")
    if given:  # an explicit artifact path wins over the cache lookup
        return Artifact(Path(given), stage=PREDICTOR_STAGE, schema_version=PREDICTOR_SCHEMA_VERSION)
    # the run's `resume` is about its own checkpoints; stage 2 always continues its own
    return predictor_artifact({**c, "resume": True})


def check_predictor_config(c: dict) -> None:
    """Refuse, before stage 2 trains it, a Π_h config that cannot serve the task: its label vocabulary
    must be the task's (:data:`trackrl_core.objects.NUM_LABELS`), its cloud size the task's ``num_points``
    and its object slots at least the task's objects (:func:`envs.commands.check_predictor_fits`
    checks a trained one the same way)."""
    if not needs_pi_h(c["reward"]) or c["reward"]["commands"][PI_H].get("artifact"):
        return   # no Π_h, or an explicit artifact: checked when the env's command gets it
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


def pi_h_command(c: dict, artifact: Artifact, model, device: str):
    """The factory ``f(env)`` of the Π_h command that ``TrackEnv(commands={"pi_h": f})`` builds: an
    incremental decoder of ``model`` for the env's worlds and object slots (streaming only those: the
    same function as padding to max_objects, fewer tokens) in ``reward.commands.pi_h.dtype`` (``auto``:
    bfloat16 on CUDA, float32 on CPU), with the run's ``speed`` and ``profile`` switches
    (``pi_h_graph: auto``: the CUDA graph on CUDA)."""
    from envs.commands import PredictedKeypoints

    dtype, speed = str(c["reward"]["commands"][PI_H]["dtype"]), c["speed"]
    if dtype == "auto":  # bf16 weights/activations where they pay (CUDA); outputs stay float32
        dtype = "bfloat16" if torch.device(device).type == "cuda" else "float32"
    if dtype not in DTYPES:
        raise ConfigError(f"reward.commands.pi_h.dtype={dtype!r}; expected auto or one of {DTYPES}")

    kind = str(speed.get("pi_h_decoder", "fused"))
    if kind not in DECODERS:
        raise ConfigError(f"speed.pi_h_decoder={kind!r}; expected one of {DECODERS}")
    graph = speed.get("pi_h_graph", False)
    graph = torch.device(device).type == "cuda" if graph == "auto" else bool(graph)

    def make(env) -> PredictedKeypoints:
        kw = dict(num_objects=int(env.object_clouds.shape[1]), check_labels=bool(speed["per_step_checks"]),
                  cuda_graph=graph)
        if kind == "fused":
            decoder = FusedDecoder(model, env.num_envs, env.device, getattr(torch, dtype), **kw,
                                   attention=str(speed.get("pi_h_attention", "sdpa")), compile=speed.get("pi_h_compile"))
        else:
            decoder = IncrementalPredictor(model, env.num_envs, env.device, getattr(torch, dtype), **kw)
        return PredictedKeypoints(env, decoder, source=str(artifact.path), prefetch=bool(speed["pi_h_prefetch"]),
                                  profile=bool(c["profile"]))

    return make


def build_env(c: dict, device: str, predictor: Artifact | None = None):
    """TrackEnv on ``device`` from the run config ``c`` (its ``seed`` as given), with the Π_h command
    of ``predictor`` when the preset names one (Π_h loaded here, after the caller seeded torch)."""
    from envs.env import TrackEnv

    commands = {}   # a preset that names pi_h without a predictor: refused by the env's CommandManager
    if predictor is not None:
        commands[PI_H] = pi_h_command(c, predictor, load_predictor(predictor, device), device)
    return TrackEnv({**c, "device": device}, commands=commands)


def pi_h_of(env):
    """The env's Π_h command (:class:`envs.commands.PredictedKeypoints`), None without one."""
    manager = env.command_manager
    return manager.get_term(PI_H) if PI_H in manager else None


def agent_config(c: dict, device: str | None = None) -> dict:
    """The agent group with a baseline preset's ``reward.algorithm`` merged over ``agent.algorithm``
    (conf/reward/amp.yaml, dapg.yaml) and the ``speed`` group's PPO-update options (their ``auto``
    decided for ``device``, default the config's)."""
    agent = c["agent"]
    if c["reward"].get("algorithm"):
        agent = {**agent, "algorithm": {**agent["algorithm"], **c["reward"]["algorithm"]}}
    return apply_speed(agent, c["speed"], device or c.get("device", "cpu"))


@dataclass
class Stage3:
    """What :func:`build_stage3` builds (``benchmarks/e2e_speed.py`` times these same pieces)."""
    env: object                      # envs.env.TrackEnv
    ienv: InstrumentedEnv
    pi_h: object | None              # the env's Π_h command (envs.commands.PredictedKeypoints) or None
    runner: TrackrlRunner
    agent: dict                      # the agent group, with a baseline preset's algorithm merged in
    upstream: dict
    predictor: Artifact | None       # the stage-2 artifact of the Π_h command


def build_stage3(c: dict, run_dir: Path, rank: RankInfo, device: str) -> Stage3:
    """Steps 1-3 of the module docstring for the resolved run config ``c`` on ``device``."""
    # ranks != 0 enter after rank 0 found/built stages 1-2 and its env: they only read the cache
    c_dev = {**c, "device": device, **({} if rank.is_writer else {"force": False})}
    with writer_first(rank, "upstream"):
        predictor = predictor_of(c_dev)
        upstream = {} if predictor is None else {"predictor": predictor.digest}
        seed = rank_seed(int(c["seed"]), rank)
        torch.manual_seed(seed)
        np.random.seed(seed)
        env = build_env({**c, "seed": seed}, device, predictor)
    pi_h = pi_h_of(env)
    agent = agent_config(c, device)
    per_step = bool(c["speed"]["per_step_checks"])
    nan_checks = bool(agent["check_for_nan"])
    # without per-step checks the env wrapper checks rsl-rl's NaN conditions once per rollout instead
    ienv = InstrumentedEnv(env, pi_h, profile=bool(c["profile"]), check_actions=nan_checks,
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
    return Stage3(env, ienv, pi_h, runner, agent, upstream, predictor)
