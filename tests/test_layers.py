"""The import graph has floors: every module imports only its own floor or the floors below, a stage
reads an earlier stage only through that stage's contract, nothing imports an entry point, and no
import circle exists. Read from the sources with ``ast`` (every import, also those inside functions).

A module's floor is its folder's (docs/architecture.md), bottom to top:
  0 foundations      trackrl_core/      errors, artifacts, cache, config, devices, ...
  1 stage 1          data_pipeline/     human motion -> human_motion.mcap
  2 stage 2          predictor/         Π_h -> predictor.mcap
  3 stage 3, env     envs/              the batched mujoco-warp env
  4 stage 3, learn   runners/           PPO, baselines, retargeting, run.mcap, reports
  5 commands         trackrl/           run, play, report, retarget, mcap_check
Each floor is a top-level folder, so the folders alone show the floors.
The entry points are the console scripts' modules (pyproject.toml) and the commands' floor.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("trackrl", "trackrl_core", "data_pipeline", "predictor", "envs", "runners")
# (floor, stage) of a module by the longest folder that holds it; stage None: not a stage (foundations, commands)
FLOORS = {"trackrl_core": (0, None), "data_pipeline": (1, 1), "predictor": (2, 2), "envs": (3, 3),
          "runners": (4, 3), "trackrl": (5, None)}
TOP = max(floor for floor, _ in FLOORS.values())
# what a later stage may import of an earlier one: the package's public API and its artifact schema
CONTRACTS = {1: {"data_pipeline", "data_pipeline.schema"}, 2: {"predictor", "predictor.artifact"}}
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def sources() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules ``name`` imports (``from a import b`` counts as ``a.b`` when that is a
    module, as ``a`` otherwise)."""
    found = set()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([node.module] if node.module else []))
            subs = {f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in known}
            found |= subs
            if len(subs) < len(node.names):   # a name defined in ``base`` itself, not a submodule
                found.add(base)
    return {m for m in found if m in known and m != name}


def place(name: str) -> tuple[int, int | None]:
    path = name.replace(".", "/")
    best = max((f for f in FLOORS if path == f or path.startswith(f + "/")), key=len)
    return FLOORS[best]


def entry_points(graph: dict[str, set[str]]) -> set[str]:
    return {target.partition(":")[0] for target in SCRIPTS.values()} | {m for m in graph if place(m)[0] == TOP}


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    src = sources()
    return {name: imports(name, path, set(src)) for name, path in src.items()}


def test_every_module_has_a_floor(graph):
    assert {"trackrl_core.errors", "data_pipeline.build", "predictor.fit", "envs.env", "runners.train"} <= set(graph)
    assert {place(m)[0] for m in graph} == {0, 1, 2, 3, 4, 5}
    assert {m for m in graph if place(m)[0] == TOP} >= {"trackrl.run", "trackrl.play", "trackrl.report",
                                                        "trackrl.retarget", "trackrl.mcap_check"}


def test_no_import_runs_up_a_floor(graph):
    up = [f"{m} (floor {place(m)[0]}) imports {d} (floor {place(d)[0]})"
          for m, deps in graph.items() for d in deps if place(d)[0] > place(m)[0]]
    assert not up, "\n".join(up)


def test_a_stage_reads_an_earlier_stage_only_through_its_contract(graph):
    bad = []
    for m, deps in graph.items():
        floor, stage = place(m)
        for d in deps:
            dep_stage = place(d)[1]
            if stage is not None and dep_stage is not None and dep_stage < stage and d not in CONTRACTS[dep_stage]:
                bad.append(f"{m} (stage {stage}) imports {d}, inside stage {dep_stage} (its contract: "
                           f"{sorted(CONTRACTS[dep_stage])})")
    assert not bad, "\n".join(bad)


def test_nothing_imports_an_entry_point_and_entry_points_are_thin(graph):
    entries = entry_points(graph)
    assert not [(m, d) for m, deps in graph.items() for d in deps if d in entries]
    scripts = {target.partition(":")[0] for target in SCRIPTS.values()}
    long = {m: n for m in scripts if (n := len(sources()[m].read_text().splitlines())) > 60}
    assert not long, f"entry points hold the work instead of calling it: {long}"


def test_no_import_circle(graph):
    state: dict[str, int] = {}          # 1: on the current path, 2: done
    circles = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                circles.append(" -> ".join(path[path.index(d):] + [d]))
            elif d not in state:
                visit(d, path + [d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not circles, "\n".join(circles)


def test_the_checks_see_a_violation(tmp_path):
    """A foundation with a lazy import of a runner and a relative import: both are found, the first
    runs up four floors."""
    mod = tmp_path / "errors.py"
    mod.write_text("from .stage import to_dict\n\n\ndef f():\n    import runners.train\n")
    found = imports("trackrl_core.errors", mod, {"trackrl_core.errors", "trackrl_core.stage", "runners.train"})
    assert found == {"trackrl_core.stage", "runners.train"}
    assert place("runners.train")[0] - place("trackrl_core.errors")[0] == 4
    assert place("predictor.fit") == (2, 2) and place("trackrl.run") == (5, None)
    assert place("trackrl_core.stage") == (0, None) and place("trackrl") == (5, None)


def test_console_scripts_name_the_entry_points(graph):
    import importlib

    assert {"trackrl-run", "trackrl-play", "trackrl-report", "trackrl-predictor", "trackrl-data"} <= set(SCRIPTS)
    for name, target in SCRIPTS.items():
        module, _, attr = target.partition(":")
        assert module in graph and callable(getattr(importlib.import_module(module), attr)), name
    # the commands' floor holds the commands: each top-floor module (but the package's face) is run by name
    top = {m for m in graph if place(m)[0] == TOP} - {"trackrl"}
    assert all('if __name__ == "__main__":' in sources()[m].read_text() for m in top), top
