"""The best policy of a task x robot x reward, kept in the repository (``models/<task>-<robot>-<reward>/``).

Learning runs are longer than one GPU burst, so a run continues across bursts through its own
resume, and its best policy so far is kept small enough to travel with the working tree:

    models/<task>-<robot>-<reward>/
        .hydra/            the run's saved config (config.yaml, overrides.yaml; not hydra.yaml, which
                           records the machine's paths)
        model_<it>.pt      actor and critic with their observation normalisers, the iteration, the
                           curves; no optimiser state (a continuation restarts Adam: TrackrlRunner.resume)
        curve.csv          one row per iteration: agent steps, success, lifted, closest fingertip, return
        best.json          the score it was kept for, the run's name and command, when
        predictor.mcap     reward=ours: the Π_h the run was trained with (when given), which
                           ``trackrl.play`` then uses instead of looking the stage-2 cache up

It is a run folder to ``trackrl.play`` (``python -m trackrl.play run=models/...``) and to
``trackrl.run`` (``hydra.run.dir=<a copy> resume=true`` continues it). :func:`keep_best` replaces it
only with a run that scores higher (:func:`score`); the write goes to a temporary folder renamed
into place, so a failure leaves the kept one whole.
"""

from __future__ import annotations

import csv
import datetime as _dt
import json
import os
import shutil
from pathlib import Path

import torch
from omegaconf import OmegaConf

from trackrl_core.errors import ConfigError

TAIL = 10   # iterations averaged for the score: one iteration's success rate is noisy


def _mean(rows: list[dict], get) -> float:
    vals = [v for v in (get(r) for r in rows) if v is not None and v == v]
    return sum(vals) / len(vals) if vals else 0.0


def score(curves: list[dict]) -> tuple[float, float, float]:
    """(success, lifted, -closest fingertip m), each the mean of the last ``TAIL`` iterations: success
    first (of the episodes that started at home); before any success, lifting; before any lift, how
    close the hand comes."""
    tail = curves[-TAIL:]
    # a run with the reset curriculum (envs/pregrasp.py) is scored on its episodes that started at home
    home = lambda r: r.get("log", {}).get("Episode/success_home", r.get("success_rate"))
    return (_mean(tail, home),
            _mean(tail, lambda r: r.get("log", {}).get("Metrics/lifted")),
            -_mean(tail, lambda r: r.get("log", {}).get("Metrics/closest_fingertip_m")))


def model_name(config: dict) -> str:
    return f"{config['task']['name']}-{config['robot']['name']}-{config['reward']['method']}"


def write_curve(path: Path, curves: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["iteration", "agent_steps", "success", "lifted", "closest_fingertip_m", "mean_return",
                    "pred_err_mm"])
        for r in curves:
            log = r.get("log", {})
            w.writerow([r["iteration"], r["agent_steps"], r.get("success_rate"), log.get("Metrics/lifted"),
                        log.get("Metrics/closest_fingertip_m"), r.get("mean_return"), log.get("/track/pred_err_mm")])


def run_command(run_dir: Path) -> str:
    """The ``python -m trackrl.run`` command line of the run (its saved overrides; ``hydra.*`` ones,
    which name the machine's folders, left out), or "" for a run not launched by the command."""
    overrides = run_dir / ".hydra" / "overrides.yaml"
    if not overrides.is_file():
        return ""
    typed = [str(o) for o in OmegaConf.load(overrides) if not str(o).lstrip("+~").startswith("hydra.")]
    return " ".join(["python -m trackrl.run", *typed])


def keep_best(run_dir: str | os.PathLike, models_dir: str | os.PathLike = "models", note: str = "",
              predictor: str | os.PathLike | None = None) -> tuple[Path, bool, str]:
    """Copy ``run_dir``'s newest checkpoint (and ``predictor``, the run's Π_h artifact) into
    ``models_dir/<name>/`` if it scores higher than the one kept there. Returns (folder, replaced, why)."""
    from runners.runner import newest_loadable_checkpoint

    run_dir = Path(run_dir)
    found = newest_loadable_checkpoint(run_dir)
    if found is None:
        raise ConfigError(f"{run_dir}: no loadable model_<it>.pt to keep")
    ckpt, it, saved = found
    infos = saved.get("infos") or {}
    config, curves = infos.get("config"), infos.get("curves") or []
    if not config or not curves:
        raise ConfigError(f"{ckpt}: no config or curves in its infos (not a trackrl.run checkpoint)")
    new = score(curves)
    dest = Path(models_dir) / model_name(config)
    if (dest / "best.json").exists():
        old = tuple(json.loads((dest / "best.json").read_text())["score"])
        if new <= old:
            return dest, False, f"kept {dest} (score {old} >= {new})"
    tmp = dest.with_name(f".{dest.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    (tmp / ".hydra").mkdir()
    if (run_dir / ".hydra").is_dir():
        for name in ("config.yaml", "overrides.yaml"):
            if (run_dir / ".hydra" / name).exists():
                shutil.copyfile(run_dir / ".hydra" / name, tmp / ".hydra" / name)
    else:   # a run trained by calling runners.train.train: its config as the checkpoint holds it
        OmegaConf.save(OmegaConf.create(config), tmp / ".hydra" / "config.yaml")
    slim = {k: v for k, v in saved.items() if k in ("actor_state_dict", "critic_state_dict", "iter")}
    # the curves and config, not the RNG state: a continuation draws its own noise
    slim["infos"] = {"config": config, "curves": curves}
    torch.save(slim, tmp / f"model_{it}.pt")
    write_curve(tmp / "curve.csv", curves)
    if predictor is not None:
        shutil.copyfile(predictor, tmp / "predictor.mcap")
    last = curves[-1]
    # the run's name and command, not its folder: an absolute path of the machine it was kept on means
    # nothing on a fresh clone (and tells of that machine)
    meta = {"score": list(new), "score_terms": ["success", "lifted", "-closest_fingertip_m"], "iteration": it,
            "agent_steps": last["agent_steps"], "run": run_dir.resolve().name, "command": run_command(run_dir),
            "device": config.get("device"),
            "kept": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "note": note}
    (tmp / "best.json").write_text(json.dumps(meta, indent=1) + "\n")
    old_dir = dest.with_name(f".{dest.name}.old")
    shutil.rmtree(old_dir, ignore_errors=True)
    if dest.exists():
        dest.rename(old_dir)
    tmp.rename(dest)
    shutil.rmtree(old_dir, ignore_errors=True)
    return dest, True, f"kept {dest}: iteration {it}, {last['agent_steps']} agent steps, score {new}"
