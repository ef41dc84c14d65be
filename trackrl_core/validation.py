"""``validate(cfg, groups)``: check a composed stage config before any work starts.

Every entry point's plain function calls it right after composing (stage 1:
:data:`~trackrl_core.config_schema.STAGE1`, stage 2: ``STAGE2``, stage 3: ``STAGE3``). It checks the
types and ranges of :mod:`trackrl_core.config_schema` -- for the task and the robot, the ``KEYS`` of
the module their yaml names (:func:`code_rules`) --, refuses NaN/inf in every float of the groups it
reads, checks what must exist (a DexYCB root, a file a rule names, such as a custom robot's MJCF) and
that ``artifacts_dir`` is writable (probed with a temporary file), and for stage 3 that the Π_h it
would train fits the task (label vocabulary, cloud size) -- all before minutes of stage 1-2 work.
Every problem found is named in one :class:`~trackrl_core.errors.ConfigError` line: ``key=value:
expected ...``. The task and robot registries run the same check on their group alone when they
build one (an env composed without a stage's validation).
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterable, Iterator

from trackrl_core.config_schema import CODE_GROUPS, GROUPS, Rule
from trackrl_core.errors import ConfigError, DataError

ROOT = Path(__file__).resolve().parents[1]

_ABSENT = object()
_MISSING = "???"


def plain(cfg) -> dict:
    """A resolved plain dict of ``cfg`` (a DictConfig or dict); a broken interpolation is a ConfigError."""
    if isinstance(cfg, dict):
        return cfg
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    except OmegaConfBaseException as e:
        raise ConfigError(f"config does not resolve: {str(e).splitlines()[0]}") from None


def _expand(node: Any, parts: list[str], prefix: str) -> Iterator[tuple[str, Any]]:
    """(dotted path, value) of every key matching ``parts`` (``*``: each key of a mapping)."""
    if not parts:
        yield prefix, node
        return
    head, rest = parts[0], parts[1:]
    if not isinstance(node, dict):
        yield (f"{prefix}.{head}" if prefix else head), _ABSENT
        return
    keys = list(node) if head == "*" else [head]
    for k in keys:
        yield from _expand(node.get(k, _ABSENT), rest, f"{prefix}.{k}" if prefix else str(k))


def _number(v: Any, integer: bool) -> bool:
    if isinstance(v, bool):
        return False
    return isinstance(v, int) if integer else isinstance(v, (int, float))


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"   # 4294967295, not 4.29497e+09


def _bounds(rule: Rule) -> str:
    lo = "" if rule.lo is None else (f" > {_num(rule.lo)}" if rule.lo_open else f" >= {_num(rule.lo)}")
    hi = "" if rule.hi is None else (f" < {_num(rule.hi)}" if rule.hi_open else f" <= {_num(rule.hi)}")
    return (lo + ("," if lo and hi else "") + hi) if (lo or hi) else ""


def _in_range(v: float, rule: Rule) -> bool:
    if not math.isfinite(v):
        return False
    if rule.lo is not None and (v <= rule.lo if rule.lo_open else v < rule.lo):
        return False
    return rule.hi is None or (v < rule.hi if rule.hi_open else v <= rule.hi)


def _expected(rule: Rule) -> str:
    kind = {"int": "an integer", "float": "a finite number", "bool": "true or false", "str": "a non-empty string",
            "ints": "a list of integers", "floats": "a list of finite numbers", "strs": "a list of strings",
            "list": "a list", "points": "a list of [x, y, z] points (finite numbers)",
            "map": "a mapping"}.get(rule.kind)
    if rule.kind == "choice":
        text = "one of " + ", ".join(str(c).lower() if isinstance(c, bool) else str(c) for c in rule.choices)
    else:
        text = kind + _bounds(rule)
        if rule.length is not None:
            text += f" ({rule.length} of them)"
        elif rule.min_length:
            text += f" (at least {rule.min_length})"
    return text + (" or null" if rule.null else "")


def check_value(rule: Rule, path: str, v: Any) -> str | None:
    """None if ``v`` fits ``rule``, else the one-line problem."""
    if v is _ABSENT:
        hint = f"; {rule.hint}" if rule.hint else ""
        return None if not rule.required else f"{path}: missing (expected {_expected(rule)}){hint}"
    if v == _MISSING:
        return f"{path}: required, give {path}=<value> ({_expected(rule)})"
    if v is None:
        return None if rule.null else f"{path}=null: expected {_expected(rule)}"
    ok = True
    if rule.kind in ("int", "float"):
        ok = _number(v, rule.kind == "int") and _in_range(float(v), rule)
    elif rule.kind in ("ints", "floats", "strs", "list", "points"):
        ok = (isinstance(v, list) and (rule.length is None or len(v) == rule.length) and len(v) >= rule.min_length
              and all(_element(x, rule) for x in v))
    elif rule.kind == "map":
        ok = isinstance(v, dict)
    elif rule.kind == "bool":
        ok = isinstance(v, bool)
    elif rule.kind == "str":
        ok = isinstance(v, str) and v != ""
    elif rule.kind == "choice":
        ok = any(v is c if isinstance(c, bool) or isinstance(v, bool) else v == c for c in rule.choices)
    return None if ok else f"{path}={v!r}: expected {_expected(rule)}"


def _element(x: Any, rule: Rule) -> bool:
    if rule.kind == "strs":
        return isinstance(x, str) and x != ""
    if rule.kind == "points":
        return isinstance(x, list) and len(x) == 3 and all(_number(c, False) and math.isfinite(c) for c in x)
    return rule.kind == "list" or (_number(x, rule.kind == "ints") and _in_range(float(x), rule))


def _pair_problem(rule: Rule, path: str, v: Any, c: dict) -> str | None:
    """A well-typed list that breaks its ``ordered`` / ``at_most`` rule, else None."""
    if rule.ordered and _pair(v) and v[0] > v[1]:
        return f"{path}={v}: expected [low, high] with low <= high"
    if rule.at_most:
        other = path.rpartition(".")[0] + "." + rule.at_most
        hi = _value_at_or_none(c, other)
        if isinstance(v, list) and isinstance(hi, list) and len(hi) == len(v) and all(
                _number(x, False) for x in v + hi) and any(a > b for a, b in zip(v, hi)):
            return f"{path}={v}: expected <= {other}={hi} in each coordinate"
    return None


def non_finite(node: Any, prefix: str) -> Iterator[str]:
    """Dotted paths of every NaN/inf float under ``node``."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from non_finite(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from non_finite(v, f"{prefix}[{i}]")
    elif isinstance(node, float) and not math.isfinite(node):
        yield prefix


def code_rules(c: dict, group: str) -> tuple[list[Rule], str | None]:
    """The rules the code of a :data:`~trackrl_core.config_schema.CODE_GROUPS` group declares: the
    ``KEYS`` of the module its yaml names (``<group>.module``), their paths put under ``group``, and
    None; or no rules and the one problem of finding them (a module that does not import, declares
    no ``KEYS`` or no factory)."""
    node = c.get(group)
    module = node.get("module") if isinstance(node, dict) else None
    if not isinstance(module, str) or not module:
        return [], None                          # the group's own table reports the missing module
    key = f"{group}.module={module!r}"
    try:
        code = importlib.import_module(module)
    except ImportError as e:
        return [], f"{key}: does not import ({e})"
    where = _source(code)
    factory = CODE_GROUPS[group]
    if not callable(getattr(code, factory, None)):
        return [], f"{key}: {where} defines no {factory}(cfg)"
    keys = getattr(code, "KEYS", None)
    if not isinstance(keys, (tuple, list)) or not all(isinstance(r, Rule) for r in keys):
        return [], f"{key}: {where} declares no KEYS (the rules of its yaml's keys: trackrl_core/config_schema.py)"
    hint = f"declared by the KEYS of {where}: the yaml of {group}={node.get('name')} must set it"
    return [dataclasses.replace(r, path=f"{group}.{r.path}", hint=r.hint or hint) for r in keys], None


def _source(module) -> str:
    """A module's file, relative to the repository when it is in it (for messages)."""
    path = Path(getattr(module, "__file__", None) or module.__name__)
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def group_rules(c: dict, group: str) -> tuple[list[Rule], list[str]]:
    """The rules of ``group`` (its table, plus its code's ``KEYS``) and the problems of finding them."""
    rules = list(GROUPS[group])
    if group not in CODE_GROUPS:
        return rules, []
    more, problem = code_rules(c, group)
    return rules + more, [problem] if problem else []


def problems(c: dict, groups: Iterable[str]) -> list[str]:
    """Every type/range/finiteness problem of the plain config ``c`` in ``groups`` (no side effects)."""
    found: list[str] = []
    seen: set[str] = set()   # one problem per key (a key can match a general and a specific rule)
    for group in groups:
        rules, found_rules = group_rules(c, group)
        found += found_rules + (_undeclared(c, group, rules) if group in CODE_GROUPS and not found_rules else [])
        for rule in rules:
            for path, v in _expand(c, rule.path.split("."), ""):
                msg = check_value(rule, path, v) or _pair_problem(rule, path, v, c)
                if msg and path not in seen:
                    found.append(msg)
                    seen.add(path)
        if group in c and isinstance(c[group], dict):   # a NaN reward weight, a NaN anywhere in the group
            found += [f"{p}={_value_at(c, p)}: NaN/inf is not allowed" for p in non_finite(c[group], group)
                      if not any(m.startswith(p + "=") for m in found)]
    return found + _cross_checks(c, set(groups))


def _undeclared(c: dict, group: str, rules: list[Rule]) -> list[str]:
    """The keys of a task or robot yaml that no rule declares (a typo would otherwise be ignored)."""
    node = c.get(group)
    if not isinstance(node, dict):
        return []
    declared = {r.path.split(".")[1] for r in rules if r.path.startswith(group + ".") and "." in r.path}
    if "*" in declared:
        return []
    return [f"{group}.{k}={node[k]!r}: not a key of {group}={node.get('name')}; its keys (the KEYS of "
            f"{node.get('module')} and the {group} table): {sorted(declared)}" for k in node if k not in declared]


def _value_at(c: dict, path: str) -> Any:
    node: Any = c
    for part in path.replace("[", ".[").split("."):
        node = node[int(part[1:-1])] if part.startswith("[") else node[part]
    return node


DEVICE_GROUPS = {"run", "predictor_train", "play", "retarget"}   # every command's own group that has a device


def _cross_checks(c: dict, groups: set[str]) -> list[str]:
    out = []
    dev = c.get("device")
    if groups & DEVICE_GROUPS and isinstance(dev, str) and not (
            dev in ("auto", "cpu", "cuda") or (dev.startswith("cuda:") and dev[5:].isdigit())):
        out.append(f"device={dev!r}: expected auto, cpu, cuda or cuda:N")
    if "run" in groups and _ints(c.get("eval", {}).get("worlds"), c.get("num_envs")):
        if c["eval"]["worlds"] > c["num_envs"]:
            out.append(f"eval.worlds={c['eval']['worlds']}: expected <= num_envs ({c['num_envs']})")
    world = (c.get("render") or {}).get("world")
    if "render" in groups and groups & {"run", "play"} and _ints(world, c.get("num_envs")) and world >= c["num_envs"]:
        out.append(f"render.world={world}: expected < num_envs ({c['num_envs']}), the world the videos draw")
    task = c.get("task") or {}
    agent = c.get("agent") or {}
    if {"agent", "task"} <= groups and _ints(task.get("num_points")):   # PointNet reshapes by num_points
        for net in ("actor", "critic"):
            n = (agent.get(net) or {}).get("num_points")
            if _ints(n) and n != task["num_points"]:
                out.append(f"agent.{net}.num_points={n}: expected task.num_points ({task['num_points']})")
    m = (c.get("predictor") or {}).get("model") or {}
    if "predictor" in groups and _ints(m.get("hidden"), m.get("heads")) and m["heads"] > 0 and m["hidden"] % m["heads"]:
        out.append(f"predictor.model.hidden={m['hidden']}: expected a multiple of predictor.model.heads ({m['heads']})")
    return out


def _pair(v) -> bool:
    return isinstance(v, list) and len(v) == 2 and all(_number(x, False) for x in v)


def _value_at_or_none(d: dict, dotted: str):
    for part in dotted.split("."):
        if not isinstance(d, dict) or part not in d:
            return None
        d = d[part]
    return d


def _ints(*vs) -> bool:
    return all(_number(v, True) for v in vs)


ENV_KEYS = {"artifacts_dir": "TRACKRL_ARTIFACTS"}   # keys whose default comes from an environment variable


def from_env(key: str, value) -> str:
    """`` (set by the environment variable X)`` when ``key``'s value is that variable's: the user did not
    type it, so the message must say where it came from."""
    var = ENV_KEYS.get(key)
    return f" (set by the environment variable {var}={value!r})" if var and os.environ.get(var) == str(value) else ""


def check_writable(folder: str | os.PathLike, key: str) -> None:
    """Create ``folder`` if needed and write (then delete) a temporary file in it."""
    path = Path(folder).absolute()
    where = from_env(key, folder)
    if str(folder) == "":
        raise ConfigError(f"{key}='': empty, not a folder{where}; give a folder")
    blocker = next((p for p in (path, *path.parents) if p.exists()), None)
    if blocker is not None and not blocker.is_dir():
        what = "is a file" if blocker == path else f"is under {blocker}, which is a file"
        raise ConfigError(f"{key}={str(folder)!r}: {what}, not a folder{where}; give a folder (made if missing)")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".trackrl-probe-"):
            pass
    except OSError as e:
        raise ConfigError(f"{key}={str(folder)!r}: not a writable folder ({e.strerror or e}){where}") from None


def check_artifacts_dir(folder: str) -> None:
    """A writable ``artifacts_dir``; an existing read-only one (a shared, complete cache) is accepted
    with a warning: its hits need only reads, and a miss is refused when it must write
    (:func:`trackrl_core.atomic.prepare_folder`)."""
    path = Path(folder).absolute()
    if path.is_dir() and not os.access(path, os.W_OK):
        print(f"[trackrl] warning: artifacts_dir={folder}{from_env('artifacts_dir', folder)} is read-only: only "
              f"artifacts already in it can be used")
        return
    check_writable(folder, "artifacts_dir")


def check_output_folder(folder: str | os.PathLike, key: str) -> Path:
    """An output folder that can be made where it is to be: not an existing file, under no file, in
    a writable folder. Creates nothing (a refused command leaves no empty folder behind)."""
    path = Path(folder).absolute()
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{key}={str(folder)!r}: is an existing file, not a folder; give a folder (made if missing)")
    parent = path
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(f"{key}={str(folder)!r}: {parent} is a file, so no folder can be made under it")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{key}={str(folder)!r}: {parent} is not writable")
    return path


def missing_files(c: dict, groups: Iterable[str]) -> list[str]:
    """The problems of the values of ``file`` rules (a custom robot's MJCF, Π_h's artifact) that name no file."""
    found = []
    for group in groups:
        for rule in group_rules(c, group)[0]:
            for path, v in _expand(c, rule.path.split("."), "") if rule.file else ():
                if isinstance(v, str) and v not in ("", _MISSING) and not Path(v).expanduser().is_file():
                    found.append(f"{path}={v!r}: " + ("is a folder, not a file" if Path(v).expanduser().is_dir()
                                                      else "no such file"))
    return found


def check_inputs(c: dict, groups: set[str]) -> None:
    """What else must exist on disk: the DexYCB root, the modules that references name."""
    src = c.get("source") or {}
    if "source" in groups and src.get("name") == "dexycb":
        root = src.get("root")
        if not root:
            raise ConfigError("source.root: set it to the DexYCB release folder (e.g. source.root=/data/dex-ycb)")
        if not Path(root).is_dir():
            raise DataError(f"DexYCB root {root} {'is a file' if Path(root).exists() else 'does not exist'} "
                            f"(expected the raw release folder with calibration/ and <date>-subject-XX/ "
                            f"folders; set source.root)")
    refs = [(f"agent.{k}.class_name", (c.get("agent") or {}).get(k, {}).get("class_name"))
            for k in ("actor", "critic", "algorithm") if "agent" in groups]
    for g in ("terms", "task_terms"):
        if "reward" in groups:
            refs += [(f"reward.{g}.{n}.func", t.get("func")) for n, t in ((c.get("reward") or {}).get(g) or {}).items()
                     if isinstance(t, dict)]
    for key, ref in refs:
        check_reference(key, ref)


def check_reference(key: str, ref) -> None:
    """A ``module:attr`` reference (a network class, a reward term) must import; other strings are
    names the library resolves itself (e.g. rsl-rl's ``GaussianDistribution``)."""
    if not isinstance(ref, str) or ":" not in ref:
        return
    module, _, attr = ref.partition(":")
    try:
        found = hasattr(importlib.import_module(module), attr)
    except ImportError as e:
        raise ConfigError(f"{key}={ref!r}: module {module!r} does not import ({e})") from None
    if not found:
        raise ConfigError(f"{key}={ref!r}: module {module!r} has no {attr!r}")


def validate(cfg, groups: Iterable[str], *, probe: bool = True) -> dict:
    """Check ``cfg`` (see the module docstring); returns the resolved plain dict. ``probe=False`` skips
    the checks that touch the disk (the writable probe, input files); a missing file is listed with
    the other problems."""
    groups = tuple(groups)
    c = plain(cfg)
    found = problems(c, groups) + (missing_files(c, groups) if probe else [])
    found = [m + from_env(m.split("=", 1)[0], c.get(m.split("=", 1)[0])) if "=" in m else m for m in found]
    if found:
        more = f" (and {len(found) - 8} more)" if len(found) > 8 else ""
        raise ConfigError("invalid config: " + "; ".join(found[:8]) + more)
    if probe:
        check_inputs(c, set(groups))
        if "stage" in groups:
            check_artifacts_dir(c["artifacts_dir"])
    return c
