"""One term type and one loader for every term a config names: the reward's (:mod:`envs.rewards`),
the task's observation terms (:mod:`envs.observations`) and its termination terms
(:mod:`envs.terminations`).

In a yaml a term is ``{func: "module:attr", params: {...}}`` plus its group's own keys (rewards:
``weight``; observations: ``unit``). ``func`` names a function called each step as
``f(env, **params)``; a reward term that keeps per-world state names a class instead, built once as
``cls(env, **params)`` and called as ``term(env)``, with ``reset(env_ids)`` and ``critic_state()``
(:mod:`envs.rewards`). :func:`load_term` resolves and checks a term once, on the env's reset state
before any training: a function is called once (its params and what it returns are checked), a
class is built. Any fault is one ConfigError naming the key (``<group>.<name>``) and the yaml it
comes from. (mjlab's ``ManagerTermBaseCfg`` and its reward/observation/termination configs are the
model: here one type serves every group, the group's rules are a :class:`Kind`.)
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable

import torch

from trackrl_core.errors import ConfigError, TrackrlError


@dataclass(frozen=True)
class Kind:
    """What the terms of one group are: the keys a spec needs besides ``func`` and ``params`` (and
    what they mean, for errors), what one call returns (``dims`` 1: [N], None: [N, ...]; ``dtype``
    None: any), and whether a term may be a class keeping per-world state (only the reward manager
    resets such terms)."""
    keys: tuple[str, ...] = ()
    meaning: str = ""
    dims: int | None = 1
    dtype: torch.dtype | None = None
    classes: bool = False

    @property
    def returns(self) -> str:
        return f"{'bool ' if self.dtype == torch.bool else ''}{'[N]' if self.dims == 1 else '[N, ...]'}"

    @property
    def form(self) -> str:
        extra = "".join(f", {k}: ..." for k in self.keys)
        return f"{{func: 'module:attr', params: {{...}}{extra}}}{f' ({self.meaning})' if self.meaning else ''}"

    def fits(self, value, n: int) -> bool:
        return (isinstance(value, torch.Tensor) and value.dim() >= 1 and value.shape[0] == n
                and (self.dims is None or value.dim() == self.dims)
                and (self.dtype is None or value.dtype == self.dtype))


REWARD = Kind(keys=("weight",), meaning="weight: its factor in the sum", classes=True)
OBSERVATION = Kind(keys=("unit",), meaning="unit: what the values are, e.g. 'm, table frame'", dims=None)
TERMINATION = Kind(dtype=torch.bool)


@dataclass(frozen=True)
class Term:
    """One checked term. ``func`` is what each step calls (the function, or a class term's instance)
    with ``params`` ({} for a class term: its constructor took them)."""
    name: str
    func: Callable
    params: dict
    weight: float = 1.0     # rewards: the term's weight in the sum
    unit: str = ""          # observations: what the values are (the layout the ONNX metadata carries)
    width: int = 1          # values per world (observations: measured by the check call)

    def __call__(self, env) -> torch.Tensor:
        return self.func(env, **self.params)

    @property
    def stateful(self) -> bool:
        return hasattr(self.func, "reset")


def resolve(func: str, where: str):
    """The object ``func`` ("module:attr") names; one ConfigError naming ``where`` if it cannot."""
    mod, _, attr = str(func).partition(":")
    try:
        return getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError, ValueError) as e:
        raise ConfigError(f"{where}: cannot import term func '{func}' (expected 'module:attr'): {e}") from None


def task_yaml(env) -> str:
    """The task yaml the env's task terms come from, as Hydra's search path names it."""
    return f"task/{getattr(env.task, 'name', '<name>')}.yaml"


def load_term(env, spec, kind: Kind, key: str, source: str) -> Term:
    """The term ``spec`` at config key ``key`` (``<group>.<name>``) of the yaml ``source``, checked
    on the env's current state."""
    where = f"{key} ({source})"
    if not isinstance(spec, dict) or "func" not in spec or any(k not in spec for k in kind.keys):
        raise ConfigError(f"{where}: expected {kind.form}, got {spec!r}")
    unknown = sorted(set(spec) - {"func", "params", *kind.keys})
    if unknown:
        raise ConfigError(f"{where}: unknown keys {unknown}; expected {kind.form}")
    if not isinstance(spec.get("params") or {}, dict):
        raise ConfigError(f"{where}: params must be a mapping, got {spec['params']!r}")
    fn = resolve(spec["func"], where)
    is_class = isinstance(fn, type)
    if is_class and not kind.classes:
        raise ConfigError(f"{where}: {spec['func']} is a class; only reward terms may keep per-world state")
    params = dict(spec.get("params") or {})
    try:
        weight = float(spec.get("weight", 1.0))
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: weight must be a number, got {spec['weight']!r}") from None
    try:    # a class is built (calling a stateful term would change its state), a function called
        func, value = (fn(env, **params), None) if is_class else (fn, fn(env, **params))
    except ConfigError as e:
        raise ConfigError(str(e) if str(e).startswith(key) else f"{where}: {e}") from None
    except TrackrlError:
        raise       # a missing artifact or bad data: its own message names the file
    except TypeError as e:
        raise ConfigError(f"{where}: bad params {spec.get('params') or {}} for {spec['func']}: {e}") from None
    except Exception as e:
        raise ConfigError(f"{where}: {spec['func']} fails on the reset state: {type(e).__name__}: {e}") from e
    if value is not None and not kind.fits(value, env.num_envs):
        got = f"{value.dtype} {list(value.shape)}" if isinstance(value, torch.Tensor) else type(value).__name__
        raise ConfigError(f"{where}: {spec['func']} returned {got}; expected {kind.returns} (N = {env.num_envs})")
    if hasattr(func, "reset") and not callable(getattr(func, "critic_state", None)):
        raise ConfigError(f"{where}: {type(func).__name__} keeps per-world state (it has reset) but declares "
                          "none for the critic (critic_state)")
    width = 1 if value is None else value.reshape(env.num_envs, -1).shape[1]
    return Term(key.rpartition(".")[2], func, {} if is_class else params, weight,
                str(spec.get("unit", "")), width)


def load_terms(env, specs, kind: Kind, group: str, source: str) -> list[Term]:
    """Every term of ``specs`` ({name: spec}, the config key ``group``), in order (:func:`load_term`)."""
    if not isinstance(specs or {}, dict):
        raise ConfigError(f"{group} ({source}): expected {{name: {kind.form}}}, got {specs!r}")
    return [load_term(env, spec, kind, f"{group}.{name}", source) for name, spec in (specs or {}).items()]
