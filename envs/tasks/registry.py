"""Task registry: a task yaml's ``module`` names the module whose ``make_task(cfg)`` builds it.

That module also declares the rules of the yaml's keys (``KEYS``: :mod:`envs.tasks.base`), which
:func:`trackrl_core.validation.validate` checks when a stage's config is composed, and
:func:`make_task` again before it builds the task. The built-in tasks are the modules in
``envs/tasks`` that define ``make_task`` and ``KEYS``, each with its config ``conf/task/<name>.yaml``
(``tests/test_tasks.py`` sweeps :func:`known_tasks`); a task elsewhere (a test's own, a user's
package) is one module plus one yaml on Hydra's search path, shared files untouched.
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

from envs.tasks.base import Task
from trackrl_core.errors import ConfigError
from trackrl_core.validation import validate

_PKG = Path(__file__).resolve().parent


def known_tasks() -> list[str]:
    """Names of the built-in task modules (those in ``envs/tasks`` defining ``make_task`` and ``KEYS``), sorted."""
    names = [i.name for i in pkgutil.iter_modules([str(_PKG)]) if not i.name.startswith("_")]
    return sorted(n for n in names if _is_task(importlib.import_module(f"envs.tasks.{n}")))


def _is_task(module) -> bool:
    """A task module: its ``make_task`` and its ``KEYS`` (this registry's ``make_task`` is not one)."""
    return hasattr(module, "make_task") and hasattr(module, "KEYS")


def make_task(cfg: dict) -> Task:
    module = cfg.get("module") if isinstance(cfg, dict) else None
    if not module:
        raise ConfigError(f"task: no 'module' naming the task's code (compose conf/task/<name>.yaml; "
                          f"built-in tasks: {known_tasks()})")
    try:
        found = importlib.import_module(str(module))
    except ImportError as e:
        raise ConfigError(f"task.module={module!r}: does not import ({e}); built-in tasks: {known_tasks()}") from None
    validate({"task": cfg}, ["task"], probe=False)   # its KEYS, as at compose time (an env built from a bare compose)
    return found.make_task(cfg)
