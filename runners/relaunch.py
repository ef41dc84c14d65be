"""``python -m trackrl.run hydra.run.dir=<run folder> [overrides]``: continue a run with its own config.

Hydra composes a relaunch from the defaults plus what is typed now, so a ``scale=demo`` run launched
again with only ``hydra.run.dir=<folder>`` would come back with the paper-size Π_h and 64 worlds. And
Hydra writes the folder's ``.hydra/`` record (config, overrides) before the job starts, so a relaunch
refused inside the job would already have replaced the run's record with the refused config.

:func:`restore_run_overrides` runs before Hydra does: when ``hydra.run.dir`` names a folder that holds
a run's ``.hydra/config.yaml``, the run's saved overrides (``.hydra/overrides.yaml``) are put in front
of the new ones (and its ``hydra.searchpath``, from ``.hydra/hydra.yaml``, unless one is typed: a task or
robot kept outside the package is found through it), the result is composed and compared with the
saved config, read in today's keys (:mod:`runners.saved_config`). Keys that differ
(except :data:`runners.resume.FREE_KEYS`, which do not change what is trained) are refused, listed
with both values, before anything is written; ``resume=true`` accepts them (continue the checkpoint
with the new values, e.g. a higher ``agent.max_iterations``) and ``resume=false`` starts over with the
config as typed in a folder that holds no checkpoint yet (one that does is refused:
:func:`runners.resume.plan`). A saved ``resume=`` is not restored: it was how that launch treated the
folder, and a restored ``resume=false`` would start the run over on its own checkpoints. The combined config is validated here too
(:func:`trackrl_core.validation.validate`), so a bad value never reaches Hydra's record either.
Multirun (``-m``) and Hydra's own flags (``--help``, ``--cfg``...) are left to Hydra.
"""

from __future__ import annotations

from pathlib import Path

from runners.resume import FREE_KEYS, comparable, differences
from trackrl_core.errors import ConfigError
from trackrl_core.stage import override_value  # noqa: F401 (runners.launch imports it from here)

RUN_DIR_KEYS = ("hydra.run.dir", "+hydra.run.dir", "++hydra.run.dir")
SEARCHPATH = "hydra.searchpath"


def override_key(override: str) -> str:
    """``'+a.b=1'`` -> ``'a.b'`` (Hydra's override grammar: optional ``+``/``++``/``~`` prefix)."""
    return override.split("=", 1)[0].lstrip("+~")


def _value(overrides: list[str], key: str) -> str | None:
    found = [o.split("=", 1)[1] for o in overrides if "=" in o and override_key(o) == key]
    return found[-1] if found else None


def _resolved(cfg) -> dict:
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    except OmegaConfBaseException:   # e.g. an env variable gone: compare the interpolations as written
        return OmegaConf.to_container(cfg, resolve=False)  # type: ignore[return-value]


def _show(v) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _get(d, dotted: str):
    for part in dotted.split("."):
        if not isinstance(d, dict) or part not in d:
            return "<absent>"
        d = d[part]
    return d


def restore_run_overrides(args: list[str], log=print) -> list[str]:
    """The command-line arguments to hand to Hydra (see the module docstring); raises ConfigError for
    a refused relaunch, before anything is written."""
    if any(a.startswith("-") for a in args):
        return args
    run_dir = next((override_value(a) for a in args if "=" in a and override_key(a) == "hydra.run.dir"), None)
    if run_dir is None:
        return args
    from trackrl_core.stage import check_run_dir

    check_run_dir(args)                          # Hydra would fail on an unwritable one with a traceback
    record = Path(run_dir) / ".hydra"
    if not (record / "config.yaml").is_file():
        return args                                  # a new folder: an ordinary launch
    mode = _value(args, "resume")
    if mode is not None and mode.lower() == "false":
        return args                                  # start over in this folder, with the config as typed

    from runners.saved_config import current, current_override   # a run saved before today's keys
    from trackrl_core.config_schema import STAGE3
    from trackrl_core.stage import compose
    from trackrl_core.validation import validate

    if not (record / "overrides.yaml").is_file():   # without it the defaults would pass for the run's values
        raise ConfigError(f"cannot relaunch {run_dir}: its saved record {record / 'overrides.yaml'} is missing (the "
                          f"command line the run was launched with); put it back, or choose another hydra.run.dir. "
                          f"Nothing was written")
    saved_overrides = [current_override(str(o)) for o in _load(record / "overrides.yaml", run_dir)]
    typed = [a for a in args if not override_key(a).startswith("hydra.")]
    typed_keys = {override_key(a) for a in typed}
    # a saved resume= said how that launch treated the folder, not what this one should: restored, a
    # resume=false would start the run over on its own checkpoints (resume=auto continues them)
    combined = [o for o in saved_overrides if override_key(o) not in typed_keys
                and not override_key(o).startswith("hydra.") and override_key(o) != "resume"] + typed
    # a task or robot kept outside the package is found through the run's hydra.searchpath
    search = [a for a in args if override_key(a) == SEARCHPATH] or _saved_searchpath(record)
    try:
        composed = compose("run", search + combined)
    except Exception as e:  # Hydra's own refusal (an unknown group or key): one line
        raise ConfigError(f"cannot relaunch {run_dir}: {str(e).splitlines()[0]}") from None
    saved = comparable(current(_resolved(_load(record / "config.yaml", run_dir))))
    changed = differences(comparable(_resolved(composed)), saved)
    changed = [k for k in changed if k.split(".")[0] not in FREE_KEYS]
    if changed and not (mode is not None and mode.lower() == "true"):
        mine = _resolved(composed)
        listed = "; ".join(f"{k}: run {_show(_get(saved, k))}, now {_show(_get(mine, k))}" for k in changed[:8])
        more = f" (and {len(changed) - 8} more)" if len(changed) > 8 else ""
        raise ConfigError(f"relaunch of {run_dir} refused: {len(changed)} key(s) differ from the run's saved "
                          f"config (.hydra/config.yaml): {listed}{more}; resume=true continues the run with "
                          f"the new values, or choose another "
                          f"hydra.run.dir. Nothing was written")
    validate(composed, STAGE3, probe=False)
    saved_search = [o for o in search if o not in args]
    restored = [o for o in combined if o not in typed] + saved_search
    if restored:
        log(f"[trackrl] {run_dir}: the run's saved config is restored ({' '.join(restored)})")
    return combined + saved_search + [a for a in args if override_key(a).startswith("hydra.")]


def _saved_searchpath(record: Path) -> list[str]:
    """The ``hydra.searchpath`` override the run was launched with (Hydra's ``.hydra/hydra.yaml``)."""
    from omegaconf import OmegaConf

    if not (record / "hydra.yaml").is_file():
        return []
    saved = OmegaConf.select(OmegaConf.load(record / "hydra.yaml"), "hydra.overrides.hydra", default=None) or []
    return [str(o) for o in saved if override_key(str(o)) == SEARCHPATH]


def _load(path: Path, run_dir) -> object:
    """A file of the run's saved record, or one line naming it where it is not readable YAML."""
    from omegaconf import OmegaConf

    try:
        return OmegaConf.load(path)
    except Exception as e:
        raise ConfigError(f"cannot relaunch {run_dir}: its saved record {path} is not readable "
                          f"({' '.join(str(e).split())[:200]}); put the run's file back, or choose another "
                          f"hydra.run.dir. Nothing was written") from None
