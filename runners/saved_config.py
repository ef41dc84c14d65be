"""Run configs saved by earlier versions, in today's keys: the one place that translates them.

``trackrl.play`` (:func:`runners.play.run_config`) and the report read saved configs through here, so a
run folder written before a config change (``models/`` keeps some) still plays.

* :func:`with_task_terms` — a task saved before task yamls named their module and terms gets them from
  the task's current yaml (conf/task/<name>.yaml).
* :func:`with_robot_module` — a robot saved before robot yamls named their module gets
  ``module: envs.robots.<name>`` (the built-in of its name).
* :func:`with_moved_terms` — a term saved under a module it has since left (cabinet's drawer terms,
  now in :mod:`envs.tasks.cabinet`) names its current module.
* :func:`with_current_reward` — a reward preset saved before Π_h became an env command and AMP's style
  reward moved into its algorithm:

  - ``terms.track {func: OLD_TRACKING_TERM, weight, params: {artifact, norm, scale, dtype}}`` becomes
    ``commands.pi_h {artifact, dtype}`` and ``terms.track {func: envs.rewards:track, weight: weight *
    scale, params: {command: pi_h, norm}}`` (r_track's three multipliers were reward.scale × weight ×
    params.scale; ``params.scale`` is folded into the weight);
  - ``terms.amp {func: OLD_STYLE_TERM, weight, params: {window, ...}}`` becomes
    ``observations.fingertip_window.steps = window``, ``algorithm.style_weight = weight × scale`` and
    ``algorithm.amp_cfg`` = the other params (conf/reward/amp.yaml).
* :func:`current_override` — a saved command-line override of a key that has moved (the tracking term's
  ``reward.terms.track.params.artifact`` / ``dtype``, now ``reward.commands.pi_h.*``), in today's key;
  the relaunch (:mod:`runners.relaunch`) replays a run's saved overrides through it.
"""

from __future__ import annotations

import copy

OLD_TRACKING_TERM = "runners.tracking:TrackingReward"   # r_track's func in configs saved before commands
OLD_STYLE_TERM = "runners.amp:AdversarialReward"          # AMP's style term in configs saved before then
TASK_KEYS = ("module", "observations", "terminations")
MOVED_OVERRIDES = {f"reward.terms.track.params.{k}": f"reward.commands.pi_h.{k}" for k in ("artifact", "dtype")}
MOVED_TERMS = {f"envs.rewards:{name}": f"envs.tasks.cabinet:{name}"
               for name in ("drawer_open", "handle_grasp", "OpeningProgress")}


def current(c: dict) -> dict:
    """``c`` with every translation below applied (a current config comes back as it is)."""
    return with_current_reward(with_moved_terms(with_robot_module(with_task_terms(c))))


def current_override(override: str) -> str:
    """``key=value`` (optionally ``+``/``++``/``~`` prefixed) with a moved key in today's name."""
    key, eq, value = override.partition("=")
    prefix = key[: len(key) - len(key.lstrip("+~"))]
    moved = MOVED_OVERRIDES.get(key[len(prefix):])
    return f"{prefix}{moved}{eq}{value}" if moved else override


def with_robot_module(c: dict) -> dict:
    """A run config whose robot names no ``module`` gets the built-in robot of its name."""
    robot = c.get("robot")
    if not isinstance(robot, dict) or "module" in robot or "name" not in robot:
        return c
    return {**c, "robot": {**robot, "module": f"envs.robots.{robot['name']}"}}


def with_moved_terms(c: dict) -> dict:
    """A run config whose task or reward terms name a func that has moved, with its current name."""
    def moved(node):
        if isinstance(node, dict):
            return {k: (MOVED_TERMS.get(v, v) if k == "func" and isinstance(v, str) else moved(v))
                    for k, v in node.items()}
        return node

    return {**c, **{k: moved(c[k]) for k in ("task", "reward") if k in c}}


def with_task_terms(c: dict) -> dict:
    """A run config whose task lacks :data:`TASK_KEYS` gets them from the task's current yaml."""
    task = c.get("task") or {}
    if all(k in task for k in TASK_KEYS):
        return c
    from trackrl_core.stage import compose, to_dict

    now = to_dict(compose("env", [f"task={task.get('name')}"]))["task"]
    return {**c, "task": {**{k: now[k] for k in TASK_KEYS}, **task}}


def _old_terms(reward: dict, func: str) -> list[tuple[str, str]]:
    return [(group, name) for group in ("task_terms", "terms") for name, term in (reward.get(group) or {}).items()
            if isinstance(term, dict) and term.get("func") == func]


def with_current_reward(c: dict) -> dict:
    """A run config whose reward has the old tracking or AMP term, in today's keys (module docstring)."""
    reward = c.get("reward") or {}
    track, amp = _old_terms(reward, OLD_TRACKING_TERM), _old_terms(reward, OLD_STYLE_TERM)
    if not track and not amp:
        return c
    reward = copy.deepcopy(reward)
    for group, name in track:
        term = reward[group][name]
        params = dict(term.get("params") or {})
        reward.setdefault("commands", {})["pi_h"] = {"artifact": params.get("artifact"),
                                                     "dtype": params.get("dtype", "auto")}
        reward[group][name] = {"func": "envs.rewards:track",
                               "weight": float(term["weight"]) * float(params.get("scale", 1.0)),
                               "params": {"command": "pi_h", "norm": params.get("norm", "l2sq")}}
    for group, name in amp:
        term = reward[group].pop(name)
        params = dict(term.get("params") or {})
        reward.setdefault("observations", {})["fingertip_window"] = {"steps": int(params.pop("window"))}
        reward["algorithm"] = {**(reward.get("algorithm") or {}), "amp_cfg": params,
                               "style_weight": float(term["weight"]) * float(reward["scale"])}
    return {**c, "reward": reward}
