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


def check_internal_choices(args: Sequence[str]) -> None:
    """``task=_base``: a group file whose name starts with ``_`` holds the keys the group's configs
    share, it is not one of them (composed alone it fails with an interpolation error)."""
    for a in args:
        key, _, value = a.partition("=")
        group = key.lstrip("+~")
        for value in value.split(","):   # a sweep's choices too
            if not (value.startswith("_") and (CONF_DIR / group / f"{value}.yaml").is_file()):
                continue
            choices = sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml") if not p.stem.startswith("_"))
            raise TrackrlError(f"{group}={value}: conf/{group}/{value}.yaml holds the keys every {group} "
                               f"config shares; it is not a {group} to choose. Choose one of {', '.join(choices)}")


def check_run_dir(args: Sequence[str]) -> None:
    """A ``hydra.run.dir=<folder>`` among the command-line arguments must be a writable folder (made
    if missing): Hydra itself would stop on it with a traceback."""
    from trackrl_core.validation import check_writable

    check_internal_choices(args)   # the one command-line check every stage's entry point makes first
    for a in args:
        key, _, value = a.partition("=")
        if key.lstrip("+") == "hydra.run.dir" and value:
            check_writable(override_value(a), "hydra.run.dir")   # as Hydra takes it: quotes stripped
