"""Task registry: a task yaml's ``module`` names the module whose ``make_task(cfg)`` builds it.

The built-in tasks are the modules in ``envs/tasks`` that define ``make_task``, each with its config
``conf/task/<name>.yaml`` (``tests/test_tasks.py`` sweeps :func:`known_tasks`); a task elsewhere (a
test's own, a user's package) is one module plus one yaml on Hydra's search path, shared files untouched.
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

from envs.tasks.base import Task
from trackrl.core.errors import ConfigError

_PKG = Path(__file__).resolve().parent
_NOT_TASKS = {"base", "registry", "scene"}


def known_tasks() -> list[str]:
    names = [i.name for i in pkgutil.iter_modules([str(_PKG)])
             if i.name not in _NOT_TASKS and not i.name.startswith("_")]
    return sorted(n for n in names if hasattr(importlib.import_module(f"envs.tasks.{n}"), "make_task"))


def make_task(cfg: dict) -> Task:
    module = cfg.get("module") if isinstance(cfg, dict) else None
    if not module:
        raise ConfigError(f"task: no 'module' naming the task's code (compose conf/task/<name>.yaml; "
                          f"built-in tasks: {known_tasks()})")
    try:
        found = importlib.import_module(str(module))
    except ImportError as e:
        raise ConfigError(f"task.module={module!r} does not import ({e}); built-in tasks: {known_tasks()}") from None
    if not hasattr(found, "make_task"):
        raise ConfigError(f"task.module={module!r} defines no make_task(cfg)")
    return found.make_task(cfg)
