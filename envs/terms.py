"""Terms from config: ``{func: "module:attr", params: {...}}`` -> a callable ``f(env, **params)``.

Rewards (:mod:`envs.rewards`), the tasks' observation terms (:mod:`envs.observations`) and
termination terms (:class:`envs.env.TrackEnv`) are all named this way in the yamls.
"""

from __future__ import annotations

import importlib

from trackrl.core.errors import ConfigError


def resolve(func: str, where: str):
    """The object ``func`` ("module:attr") names; one ConfigError naming ``where`` if it cannot."""
    mod, _, attr = str(func).partition(":")
    try:
        return getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError, ValueError) as e:
        raise ConfigError(f"{where}: cannot import term func '{func}' (expected 'module:attr'): {e}") from None


def plain_terms(env, specs: dict, where: str) -> list[tuple[str, object, dict]]:
    """[(name, f, params)] of ``specs`` ({name: {func, params}}), each called once now so that a bad
    func or params is one clear error before any work."""
    out = []
    for name, spec in (specs or {}).items():
        at = f"{where}.{name}"
        if not isinstance(spec, dict) or "func" not in spec:
            raise ConfigError(f"{at}: expected {{func: 'module:attr', params: {{}}}}")
        fn, params = resolve(spec["func"], at), dict(spec.get("params") or {})
        try:
            fn(env, **params)
        except TypeError as e:
            raise ConfigError(f"{at}: bad params {params} for {spec['func']}: {e}") from None
        out.append((name, fn, params))
    return out
