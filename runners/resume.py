"""``resume`` (conf/run.yaml): whether a run continues the checkpoint found in its folder.

``resume: auto`` (the default) lets a relaunched job — Slurm requeueing it after preemption or a
time limit (:mod:`trackrl_core.preempt`), or a sweep launched again with ``hydra.sweep.dir=<its folder>``
— carry on where it stopped, without anyone typing ``resume=true``. In the run folder:

* ``run.mcap`` of the same config: the run is finished; it is not trained again (``train()``
  returns the finished run's numbers);
* checkpoints ``model_<it>.pt`` written with the same config: continue from the newest that loads
  (a torn or corrupt newer one is skipped with a warning naming it; if none loads, the folder is
  refused rather than overwritten);
* neither: start at iteration 0.

"The same config" is the resolved run config except :data:`FREE_KEYS`, which do not change what is
trained; checkpoints carry the config they were written with in ``infos["config"]`` (one written
before today's reward keys is read in them: :mod:`runners.saved_config`). A folder holding a run of
another config is refused with the keys that differ, before any work starts.
A relaunch in the folder gets the run's saved config back before Hydra starts
(:mod:`runners.relaunch`). ``resume: true`` continues the newest checkpoint whatever config wrote it (e.g. to raise
``agent.max_iterations`` of a finished run) and refuses a folder without one; ``false`` starts at 0 in a
folder that holds no run yet, and refuses one that does (two runs never share a folder).
"""

from __future__ import annotations

import copy
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from runners.runner import newest_loadable_checkpoint
from trackrl_core import atomic
from trackrl_core.errors import ArtifactError, ConfigError

FREE_KEYS = ("resume", "force", "progress", "profile")   # how a run is launched, not what it trains
_MISSING = object()


@dataclass(frozen=True)
class ResumePlan:
    checkpoint: bool            # load a model_<it>.pt of the run folder
    finished: Path | None       # this run's run.mcap: nothing left to train
    path: Path | None = None    # which: the newest one that loads (unloadable newer ones skipped, warned)


def comparable(config: dict) -> dict:
    """The part of a run config that must match for a checkpoint to be continued (JSON-normalised,
    as run.mcap stores it)."""
    c = copy.deepcopy(dict(config or {}))
    for key in FREE_KEYS:
        c.pop(key, None)
    # the speed group says how fast, not what is trained (a checkpoint written before one of its options
    # existed still continues), except share_pointnet, which makes the critic use the actor's PointNet
    if (c.pop("speed", None) or {}).get("share_pointnet"):
        c["speed"] = {"share_pointnet": True}
    return json.loads(json.dumps(c))


def differences(a, b, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two nested dicts."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b), key=str):
            out += differences(a.get(k, _MISSING), b.get(k, _MISSING), f"{prefix}{k}.")
        return out
    return [] if a == b else [prefix.rstrip(".") or "<whole config>"]


def _refuse_other_config(mine: dict, theirs, what: str) -> None:
    if theirs is None:
        raise ConfigError(f"resume=auto: {what} records no config (written by an older trackrl), so it "
                          f"cannot be matched to this run; resume=true continues it with this config, "
                          f"resume=false starts over in this folder, or choose another hydra.run.dir")
    from runners.saved_config import current   # a run saved before today's config keys

    diff = differences(mine, comparable(current(theirs)))
    if diff:
        shown = ", ".join(diff[:6]) + (f" and {len(diff) - 6} more" if len(diff) > 6 else "")
        raise ConfigError(f"resume=auto: {what} belongs to another config (differs in {shown}); "
                          f"resume=true continues it with this config, resume=false starts over in "
                          f"this folder, or choose another hydra.run.dir")


def trained_with(mine: dict | None, saved: dict) -> str:
    """``: it was trained with a config that differs in <keys>`` (resume=true takes any config; a
    changed reward or robot changes the networks' inputs), or '' if either config is unknown."""
    theirs = (saved.get("infos") or {}).get("config")
    if not mine or not theirs:
        return ""
    from runners.saved_config import current

    diff = differences(comparable(mine), comparable(current(theirs)))
    shown = ", ".join(diff[:6]) + (f" and {len(diff) - 6} more" if len(diff) > 6 else "")
    return f": it was trained with a config that differs in {shown}" if diff else ""


RECORD = ".hydra"              # Hydra's record of a launch (config.yaml, hydra.yaml, overrides.yaml)
RECORD_KEPT = ".hydra.accepted"  # the record of the last launch the run accepted


def keep_record(run_dir: Path) -> None:
    """Copy the launch record of an accepted launch aside (temp folder + rename: never half-copied).

    A relaunch of a sweep job (``-m``) gets its ``.hydra/`` rewritten by Hydra before the job starts
    (:mod:`runners.relaunch` guards single runs before Hydra); if the job then refuses the relaunch,
    :func:`restore_record` puts the accepted record back."""
    src, dst = run_dir / RECORD, run_dir / RECORD_KEPT
    if not src.is_dir():
        return
    with atomic.atomic_path(dst) as tmp:
        shutil.copytree(src, tmp)        # copy2: contents and modification times
        shutil.rmtree(dst, ignore_errors=True)


def restore_record(run_dir: Path) -> None:
    """After a refused launch: the record of the last accepted one back in ``.hydra/`` (if kept)."""
    kept = run_dir / RECORD_KEPT
    if not kept.is_dir():
        return
    for f in kept.iterdir():
        with atomic.atomic_path(run_dir / RECORD / f.name) as tmp:
            shutil.copy2(f, tmp)


def run_files(run_dir: Path) -> list[str]:
    """The names of a run's own results in ``run_dir`` (checkpoints, run.mcap, policy.onnx)."""
    from runners.runner import checkpoints

    return [p.name for p, _it in reversed(checkpoints(run_dir))] + [
        n for n in ("run.mcap", "policy.onnx") if (run_dir / n).exists()]


def _refuse_start_over(run_dir: Path) -> None:
    """resume=false in a folder that holds a run: starting over there would leave the old run's files
    beside the new one's (model_5.pt of one next to model_3.pt of the other, run.mcap overwritten)."""
    held = run_files(run_dir)
    if held:
        shown = ", ".join(held[:4]) + (f" and {len(held) - 4} more" if len(held) > 4 else "")
        raise ConfigError(f"resume=false: {run_dir} holds a run ({shown}); starting over there would mix two "
                          f"runs in one folder. Choose another hydra.run.dir for the new run (resume=auto "
                          f"continues this one). Nothing was written")


def one_run(run_dir: Path, chosen: Path) -> None:
    """Refuse a folder whose checkpoints are of two runs: one of a lower iteration written after
    ``chosen`` (the newest by iteration) means a run started over beside an older one (an older trackrl
    allowed it), and ``chosen`` would be the old run's."""
    from runners.runner import checkpoints

    found = dict(checkpoints(run_dir))
    it, when = found.get(chosen), chosen.stat().st_mtime
    later = [p.name for p, i in found.items() if it is not None and i < it and p.stat().st_mtime > when + 1.0]
    if later:
        raise ConfigError(f"{run_dir} mixes two runs: {', '.join(sorted(later))} written after {chosen.name}, "
                          f"the newest by iteration; give checkpoint=<file> (trackrl.play) or move one run's "
                          f"checkpoints to a folder of its own")


def plan(mode, run_dir: Path, config: dict) -> ResumePlan:
    """What ``resume=<mode>`` does in ``run_dir`` for ``config`` (see the module docstring)."""
    if mode is False:
        _refuse_start_over(run_dir)
        return ResumePlan(checkpoint=False, finished=None)
    if mode is True:
        found = newest_loadable_checkpoint(run_dir)
        if found is None:
            raise ConfigError(f"resume=true but {run_dir} holds no checkpoint (model_<it>.pt); set "
                              f"hydra.run.dir to the folder of the run to continue, or resume=false")
        one_run(run_dir, found[0])
        return ResumePlan(checkpoint=True, finished=None, path=found[0])
    if mode != "auto":
        raise ConfigError(f"resume={mode!r}: expected auto, true or false")
    mine = comparable(config)
    artifact = run_dir / "run.mcap"
    if artifact.exists():
        from runners.run_artifact import SCHEMA_VERSION, STAGE
        from trackrl_core.artifacts import Artifact

        _refuse_other_config(mine, Artifact(artifact, stage=STAGE, schema_version=SCHEMA_VERSION).meta.config,
                             f"{artifact} (a finished run)")
        return ResumePlan(checkpoint=False, finished=artifact)
    found = newest_loadable_checkpoint(run_dir)   # a torn/corrupt newest one: the one before, warned
    if found is None:
        return ResumePlan(checkpoint=False, finished=None)
    path, _it, saved = found
    one_run(run_dir, path)
    _refuse_other_config(mine, (saved.get("infos") or {}).get("config"), str(path))
    return ResumePlan(checkpoint=True, finished=None, path=path)


def finished_run(artifact: Path) -> dict:
    """A finished run's numbers from its run.mcap: ``summary``, ``curves``, ``eval``."""
    from runners.run_artifact import ITERATION_TOPIC, SCHEMA_VERSION, STAGE
    from trackrl_core.artifacts import Artifact

    art = Artifact(artifact, stage=STAGE, schema_version=SCHEMA_VERSION)
    summary = next(iter(art.messages("/run/summary")), None)
    if summary is None:
        raise ArtifactError(f"{artifact}: no /run/summary message")
    return {"summary": summary, "curves": sorted(art.messages(ITERATION_TOPIC), key=lambda r: r["iteration"]),
            "eval": next(iter(art.messages("/eval/summary")), {})}
