"""Task registry: every module in ``envs/tasks`` that defines ``make_task(cfg)`` is a task.

Its name is the module name and its config ``conf/task/<name>.yaml``; adding a task is one module
plus one yaml (``tests/test_tasks.py`` sweeps :func:`known_tasks`).
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

from envs.tasks.base import Task
from trackrl.errors import ConfigError

_PKG = Path(__file__).resolve().parent
_NOT_TASKS = {"base", "registry", "scene"}


def known_tasks() -> list[str]:
    names = [i.name for i in pkgutil.iter_modules([str(_PKG)])
             if i.name not in _NOT_TASKS and not i.name.startswith("_")]
    return sorted(n for n in names if hasattr(importlib.import_module(f"envs.tasks.{n}"), "make_task"))


def make_task(cfg: dict) -> Task:
    name = cfg.get("name") if isinstance(cfg, dict) else None
    known = known_tasks()
    if name not in known:
        raise ConfigError(f"task.name={name!r} is not a known task; known tasks: {known} "
                          f"(each is envs/tasks/<name>.py + conf/task/<name>.yaml)")
    return importlib.import_module(f"envs.tasks.{name}").make_task(cfg)
