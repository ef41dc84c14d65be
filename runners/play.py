"""``play(cfg) -> PlayResult``: watch a trained policy (``python -m trackrl.play`` wraps it).

1. Read the run folder: its saved config (``run.mcap``'s, resolved as the run used it; else
   ``.hydra/config.yaml`` of a run still training or killed; one saved by an earlier version in
   today's keys, :mod:`runners.saved_config`) and a checkpoint (``checkpoint=`` or the newest
   ``model_<it>.pt``). Every bad input is one :class:`~trackrl_core.errors.ConfigError` before the
   env is built.
2. Build the run's env with ``num_envs`` worlds and the play's ``seed`` (:func:`runners.stage3.build_env`;
   the Π_h command gets the run's predictor artifact, so Π_h's predictions are drawn too), load the
   actor into rsl-rl's runner.
3. Reset and roll the deterministic policy out for ``steps`` steps (:func:`runners.rollout.rollout`);
   with ``viewer=true`` MuJoCo's passive viewer shows world ``render.world`` as it goes.
4. Write ``play.mp4`` (``video=true``; :mod:`envs.video`) and ``play.mcap`` (stage ``play``, schema
   version 1): the rollout's Foxglove channels as in ``run.mcap`` (:func:`runners.run_artifact.write_rollout`),
   JSON ``/play/summary`` and the arrays as attachment ``rollout.npz``.
"""

from __future__ import annotations

import datetime as _dt
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from trackrl_core.config_schema import PLAY_COMMAND
from trackrl_core.errors import ArtifactError, ConfigError
from trackrl_core.schemas import BOOL, INT, INT_OR_NULL, NUM_OR_NULL, STR, STR_OR_NULL, obj
from trackrl_core.stage import setup_torch, to_dict
from trackrl_core.validation import check_output_folder, validate

STAGE = "play"
SCHEMA_VERSION = 1
SUMMARY_SCHEMA = obj({"run": STR, "checkpoint": STR, "iteration": INT_OR_NULL, "steps": INT, "worlds": INT,
                      "from_reset": BOOL, "mean_reward": NUM_OR_NULL, "success_rate": NUM_OR_NULL,
                      "pred_err_mm": NUM_OR_NULL, "video": STR_OR_NULL}, title="a play rollout")


@dataclass
class PlayResult:
    out_dir: Path
    mcap: Path
    video: Path | None
    arrays: dict
    summary: dict
    model: object                 # the env's MjModel (for envs.replay.HostReplay)
    keypoint_sites: list[int]     # site ids and weights of the robot's fingertip map
    keypoint_weights: np.ndarray


KEPT_MODELS = Path(__file__).resolve().parents[1] / "models"   # the repository's kept policies (tracked)


def default_out(run_dir: Path) -> Path:
    """``<run>/play/<date_time>``; for a policy kept in the repository's ``models/`` (tracked files: a
    play must not write into the repository), ``outputs/play/<name>/<date_time>``."""
    stamp = _dt.datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
    real = run_dir.resolve()
    if real == KEPT_MODELS or KEPT_MODELS in real.parents:
        return Path("outputs") / "play" / real.name / stamp
    return run_dir / "play" / stamp


def run_config(run_dir: Path) -> dict:
    """The run's saved config: run.mcap's metadata (resolved), else .hydra/config.yaml; in today's
    keys (:func:`runners.saved_config.current`)."""
    from runners.saved_config import current
    from trackrl_core.artifacts import Artifact

    if (run_dir / "run.mcap").exists():
        try:
            return current(Artifact(run_dir / "run.mcap", stage="run").meta.config)
        except ArtifactError as e:
            if not (run_dir / ".hydra" / "config.yaml").exists():
                raise ConfigError(f"run={run_dir}: {e}") from None
    if (run_dir / ".hydra" / "config.yaml").exists():
        return current(to_dict(OmegaConf.load(run_dir / ".hydra" / "config.yaml")))
    raise ConfigError(f"run={run_dir}: no run.mcap and no .hydra/config.yaml there: not a trackrl.run folder")


def _checkpoint(run_dir: Path, given) -> Path:
    from runners.runner import newest_loadable_checkpoint, read_checkpoint

    if given:
        path = Path(str(given))
        path = path if path.is_absolute() or path.exists() else run_dir / path
        if not path.is_file():
            what = "is a folder" if path.is_dir() else "no such file"
            raise ConfigError(f"checkpoint={given}: {what} (looked in {run_dir} too)")
        try:   # a torn or foreign file: refused now, not after the env is built
            read_checkpoint(path)
        except Exception as e:
            raise ConfigError(f"checkpoint={given}: {path} is not a loadable rsl-rl checkpoint "
                              f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from None
        return path
    found = newest_loadable_checkpoint(   # a torn newest one: the one before, with a warning
        run_dir, advice="pass checkpoint=<file> naming one that loads (trackrl.play takes no resume=)")
    if found is None:
        raise ConfigError(f"run={run_dir}: no model_<it>.pt checkpoint there (pass checkpoint=<file>)")
    from runners.resume import one_run

    one_run(run_dir, found[0])   # a folder of two runs: which one to play is the user's to say
    return found[0]


def _predictor_from_run(run_dir: Path, reward: dict) -> None:
    """Point the Π_h command at the predictor artifact the run used: the folder's own
    ``predictor.mcap`` (a kept model, runners/best_model.py), else the one run.mcap names."""
    from runners.stage3 import PI_H, needs_pi_h
    from trackrl_core.artifacts import Artifact

    if not needs_pi_h(reward):
        return
    path = run_dir / "predictor.mcap"
    if not path.exists():
        try:
            summary = next(Artifact(run_dir / "run.mcap", stage="run").messages("/run/summary"), {})
        except ArtifactError:
            return
        path = summary.get("predictor_artifact")
    if path and Path(path).exists():
        reward["commands"][PI_H] = {**reward["commands"][PI_H], "artifact": str(path)}


def _viewer(env, world: int):
    """MuJoCo's passive viewer on a host copy of the scene; an ``on_step`` that poses and syncs it."""
    if not os.environ.get("DISPLAY"):
        raise ConfigError("viewer=true needs a display (DISPLAY is not set); on a headless box use "
                          "video=true and open play.mp4, or play.mcap in Foxglove")
    import mujoco.viewer

    from envs.replay import HostReplay

    replay = HostReplay(env.mj_model, getattr(env.task, "geom_ids", []))
    handle = mujoco.viewer.launch_passive(replay.model, replay.data)
    period = float(env.control_dt)

    def on_step(rec):
        started = time.perf_counter()
        last = {k: v[-1][None] for k, v in rec.rows.items()}
        if handle.is_running():
            with handle.lock():
                replay.pose(last, 0, world)
            handle.sync()
        time.sleep(max(0.0, period - (time.perf_counter() - started)))   # about real time

    return handle, on_step


def play(cfg: DictConfig | dict, out_dir: str | Path | None = None) -> PlayResult:
    """See the module docstring. ``out_dir`` overrides ``cfg.out``."""
    from runners.rollout import rollout
    from runners.run_artifact import write_rollout
    from runners.runner import InstrumentedEnv, TrackrlRunner, train_cfg_from
    from runners.stage3 import build_env, pi_h_of, predictor_of
    from trackrl_core.devices import resolve_device
    from trackrl_core.artifacts import ArtifactWriter, file_digest

    p = validate(cfg, PLAY_COMMAND, probe=False)   # types and ranges of every key, before any work
    if not p.get("run"):
        raise ConfigError("run=<run folder> is required (the hydra.run.dir of a trackrl.run)")
    run_dir = Path(p["run"]).absolute()
    if not run_dir.is_dir():
        raise ConfigError(f"run={p['run']}: {'is a file, ' if run_dir.exists() else 'does not exist, '}not a run folder")
    world = int(p["render"]["world"])
    if not 0 <= world < int(p["num_envs"]):
        raise ConfigError(f"render.world={world}: the play has num_envs={p['num_envs']} world(s)")
    if int(p["worlds"]) > int(p["num_envs"]):
        print(f"[trackrl] worlds={p['worlds']} > num_envs={p['num_envs']}: recording the {p['num_envs']} "
              f"world(s) there are (num_envs={p['worlds']} records {p['worlds']})")
    c = run_config(run_dir)
    ckpt = _checkpoint(run_dir, p.get("checkpoint"))
    out = Path(out_dir or p.get("out") or default_out(run_dir))
    check_output_folder(out, "out")                # not found only after the whole rollout
    device = resolve_device(str(p["device"]))
    setup_torch(device)

    import torch

    torch.manual_seed(int(p["seed"]))
    _predictor_from_run(run_dir, c["reward"])
    predictor = predictor_of({**c, "device": device, "force": False})
    upstream = {} if predictor is None else {"predictor": predictor.digest}
    env = build_env({**c, "num_envs": int(p["num_envs"]), "seed": int(p["seed"])}, device, predictor)
    pi_h = pi_h_of(env)
    ienv = InstrumentedEnv(env, pi_h)
    viewer, on_step = _viewer(env, world) if p["viewer"] else (None, None)
    try:
        runner = TrackrlRunner(ienv, train_cfg_from(c["agent"], env.num_envs), log_dir=None, device=device,
                               writer=False)
        try:
            runner.load(str(ckpt), load_cfg={"actor": True}, map_location=device)
        except (RuntimeError, KeyError) as e:
            raise ConfigError(f"checkpoint={ckpt}: does not fit the run's actor ({type(e).__name__}: {e})") from None
        iteration = torch.load(ckpt, map_location="cpu", weights_only=False).get("iter")
        policy = runner.get_inference_policy(device=device)
        worlds = max(int(p["worlds"]), world + 1)
        arrays, summary = rollout(policy, ienv, pi_h, int(p["steps"]), worlds, device, on_step=on_step)
    finally:
        if viewer is not None:
            viewer.close()
    video = None
    if p["video"]:
        from envs.video import render_frames, write_mp4

        video = write_mp4(out / "play.mp4", render_frames(env.mj_model, arrays, p["render"]), 1.0 / float(arrays["dt"]))
    summary = {"run": str(run_dir), "checkpoint": str(ckpt), "iteration": iteration, **summary,
               "video": str(video) if video else None}
    with ArtifactWriter(out / "play.mcap", stage=STAGE, schema_version=SCHEMA_VERSION,
                        config={"play": p, "run": c}, upstream={**upstream, "checkpoint": file_digest(ckpt)}) as w:
        write_rollout(w, arrays, env.mj_model, float(p["world_spacing"]))
        w.write("/play/summary", summary, schema=SUMMARY_SCHEMA)
        w.attach_arrays("rollout.npz", arrays)
    result = PlayResult(out_dir=out, mcap=out / "play.mcap", video=video, arrays=arrays, summary=summary,
                        model=env.mj_model, keypoint_sites=env.site_ids.tolist(),
                        keypoint_weights=env.kp_weights.cpu().numpy())
    if callable(getattr(env, "close", None)):
        env.close()
    return result
