"""What every stage entry point shares: the config folder, config -> dict, CPU threading, and
turning a :class:`~trackrl_core.errors.TrackrlError` into one clear line instead of a traceback.

A stage is a plain function ``run(cfg) -> result`` that tests call directly, wrapped by a thin
``@hydra.main`` in its module::

    @hydra.main(config_path=str(CONF_DIR), config_name="data_pipeline", version_base="1.3")
    def main(cfg):
        with user_errors():
            run(cfg)
"""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path
from typing import Iterator, Sequence

from omegaconf import DictConfig, OmegaConf

from trackrl_core.errors import TrackrlError

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


def to_dict(cfg: DictConfig | dict) -> dict:
    """A plain resolved dict (rsl-rl mutates its config dicts; hashing needs plain data)."""
    if isinstance(cfg, dict):
        return cfg
    return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]


def setup_torch(device: str = "cpu") -> None:
    """One torch thread on CPU: on the 2-core box two threads made an MLP step 40x slower."""
    import torch

    if str(device).startswith("cpu"):
        torch.set_num_threads(1)


def headless_gl() -> str:
    """MuJoCo's GL backend for offscreen rendering: ``MUJOCO_GL`` if set, else EGL when there is no
    display (Mesa's software EGL on a CPU box, NVIDIA's on a GPU box). Call before mujoco is first
    imported: MuJoCo reads the variable once."""
    if not os.environ.get("MUJOCO_GL") and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"
    return os.environ.get("MUJOCO_GL", "glfw")


def compose(config_name: str, overrides: Sequence[str] = ()) -> DictConfig:
    """Compose a stage config outside Hydra's app runner (for tests and nested stages)."""
    from hydra import compose as _compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        return _compose(config_name=config_name, overrides=list(overrides))
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return _compose(config_name=config_name, overrides=list(overrides))


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Report a TrackrlError as ``error: <message>`` on stderr and exit with status 2; Ctrl-C is one
    line and status 130 (:func:`trackrl_core.preempt.interruptible`)."""
    from trackrl_core.preempt import interruptible

    try:
        with interruptible():
            yield
    except TrackrlError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


def override_value(override: str):
    """The value of ``key=value`` as Hydra takes it: ``hydra.run.dir='/data/é x'`` is the folder
    ``/data/é x``, without the quotes its grammar needs for such a path (a string, unless Hydra parses
    it as another type)."""
    raw = override.split("=", 1)[1]
    try:
        from hydra.core.override_parser.overrides_parser import OverridesParser

        value = OverridesParser.create().parse_override(override).value()
    except Exception:   # Hydra will refuse the override itself, with its own message
        return raw
    return value if isinstance(value, str) else raw


def check_internal_choices(args: Sequence[str], config_name: str | None = None) -> None:
    """``task=_base``: a group file whose name starts with ``_`` holds the keys the group's configs
    share, it is not one of them (composed alone it fails with an interpolation error). With
    ``config_name``: also a key added with ``+`` that no code reads (:func:`check_added_keys`)."""
    if config_name is not None:
        check_added_keys(config_name, args)
    for a in args:
        key, _, value = a.partition("=")
        group = key.lstrip("+~")
        for value in value.split(","):   # a sweep's choices too
            if not (value.startswith("_") and (CONF_DIR / group / f"{value}.yaml").is_file()):
                continue
            choices = sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml") if not p.stem.startswith("_"))
            raise TrackrlError(f"{group}={value}: conf/{group}/{value}.yaml holds the keys every {group} "
                               f"config shares; it is not a {group} to choose. Choose one of {', '.join(choices)}")


def check_run_dir(args: Sequence[str], config_name: str | None = None) -> None:
    """A ``hydra.run.dir=<folder>`` among the command-line arguments must be a writable folder (made
    if missing): Hydra itself would stop on it with a traceback."""
    from trackrl_core.validation import check_writable

    check_internal_choices(args, config_name)   # the command-line checks every stage's entry point makes first
    for a in args:
        key, _, value = a.partition("=")
        if key.lstrip("+") == "hydra.run.dir" and value:
            check_writable(override_value(a), "hydra.run.dir")   # as Hydra takes it: quotes stripped


def _first_of_sweep(override: str) -> str:
    """``seed=0,1,2`` -> ``seed=0`` (one job's value: enough to compose a config with the sweep's keys)."""
    try:
        from hydra.core.override_parser.overrides_parser import OverridesParser

        o = OverridesParser.create().parse_override(override)
        if o.is_sweep_override():
            return f"{override.split('=', 1)[0]}={next(iter(o.sweep_string_iterator()))}"
    except Exception:   # Hydra refuses it itself, with its own message
        pass
    return override


def check_added_keys(config_name: str, args: Sequence[str]) -> None:
    """``+agent.max_iteration=3`` (the spelling Hydra's own hint suggests for a key it does not know) adds
    a key no code reads: the run would silently ignore it. Refused by name, with the nearest keys there
    are; a ``+group=choice`` (``+experiment=paper_tasks``) and ``hydra.*`` keys are Hydra's own."""
    import difflib

    added = []
    for a in args:
        key = a.split("=", 1)[0]
        name = key.lstrip("+~")
        if key.startswith("+") and "=" in a and not name.startswith("hydra.") and not (
                CONF_DIR / name.replace(".", "/")).is_dir() and not name.split("@")[0] == "hydra":
            added.append((a, name))
    if not added:
        return
    rest = [_first_of_sweep(a) for a in args if "=" in a and not a.startswith("-") and a not in {x for x, _ in added}
            and not a.split("=", 1)[0].lstrip("+~").startswith("hydra")]
    try:
        base = compose(config_name, rest)
    except Exception:   # Hydra refuses the command line itself, with its own message
        return
    for a, name in added:
        parent, _, leaf = name.rpartition(".")
        node = OmegaConf.select(base, parent, default=None) if parent else base
        if OmegaConf.select(base, name, default=_ABSENT) is _ABSENT and not _declared(name):
            keys = [str(k) for k in node.keys()] if isinstance(node, DictConfig) else []
            near = difflib.get_close_matches(leaf, keys, n=3)
            hint = f"; did you mean {', '.join((parent + '.' if parent else '') + k for k in near)}?" if near else ""
            raise TrackrlError(f"{a}: {name} is not a key of the {config_name} config, so nothing would read "
                               f"it (a + adds a key){hint}")


_ABSENT = object()


def _declared(name: str) -> bool:
    """A key the schema declares (an optional one a yaml may lack), or one under a mapping of entries
    (``reward.terms.*``: a new reward term), or a task's or robot's (their own validation names a key
    their code's ``KEYS`` do not declare)."""
    from trackrl_core.config_schema import CODE_GROUPS, GROUPS

    parts = name.split(".")
    if parts[0] in CODE_GROUPS:
        return True
    for rule in (r for rules in GROUPS.values() for r in rules):
        rp = rule.path.split(".")
        star = rp.index("*") if "*" in rp else None
        if rp == parts or (star is not None and len(parts) > star and parts[:star] == rp[:star]):
            return True
    return False


_output_dir: list[Path] = []   # the Hydra run folder of this launch (noted by the stage's hydra_main)


def note_output_dir() -> None:
    """Inside a stage's ``@hydra.main``: remember the run folder Hydra made, for :func:`refusal_leaves`."""
    from hydra.core.hydra_config import HydraConfig

    _output_dir.append(Path(HydraConfig.get().runtime.output_dir))


def _hydra_files(folder: Path) -> dict[Path, tuple[bytes, int]]:
    """What Hydra writes into a run folder on a launch: ``.hydra/*.yaml`` and the job's log."""
    files = [*folder.glob(".hydra/*"), *folder.glob("*.log")] if folder.is_dir() else []
    return {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in files if p.is_file()}


@contextlib.contextmanager
def refusal_leaves(args: Sequence[str]) -> Iterator[None]:
    """Around a stage's Hydra launch: a refused launch (exit status 2) leaves its run folder as it was —
    Hydra's record and log of the launch removed, or the earlier launch's put back (bytes and mtime) —
    so that the folder is not left holding a config nobody ran. Stages 1-2 and ``trackrl.retarget``
    (``trackrl.run`` keeps its run's record itself: :func:`runners.launch.undo_refused`)."""
    typed = [override_value(a) for a in args if a.partition("=")[0].lstrip("+") == "hydra.run.dir"]
    existed = Path(typed[-1]).absolute() if typed else None
    before = _hydra_files(existed) if existed else {}
    was_dir = bool(existed and existed.is_dir())
    top = existed   # the highest folder of the path that does not exist yet (check_run_dir makes them all)
    while top is not None and not top.parent.exists() and top.parent != top:
        top = top.parent
    try:
        yield
    except SystemExit as e:
        folder = _output_dir[-1].absolute() if _output_dir else existed
        if e.code in (1, 2) and folder is not None:   # refused (2) or by Hydra itself (1); not a stop (128+n)
            _restore(folder, before, was_dir and folder == existed)
            if not was_dir and existed is not None and top is not None and folder == existed:
                for d in [existed, *existed.parents]:   # the empty folders this launch made above it
                    if d.is_dir() and not any(d.iterdir()):
                        d.rmdir()
                    if d == top or d.exists():
                        break
        raise


def _restore(folder: Path, before: dict[Path, tuple[bytes, int]], was_dir: bool) -> None:
    for p in _hydra_files(folder):
        if p in before:
            p.write_bytes(before[p][0])
            os.utime(p, ns=(before[p][1], before[p][1]))
        else:
            p.unlink(missing_ok=True)
    hydra_dir = folder / ".hydra"
    if hydra_dir.is_dir() and not any(hydra_dir.iterdir()):
        hydra_dir.rmdir()
    if not was_dir and folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()
