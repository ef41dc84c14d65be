"""The import graph has floors: every module imports only its own floor or the floors below, a stage
reads an earlier stage only through that stage's contract, nothing imports an entry point, and no
import circle exists. Read from the sources with ``ast`` (every import, also those inside functions).

Floors, bottom to top (docs/architecture.md):
  0 foundations      trackrl.{errors, schemas, artifacts, cache, checksums, objects, stage, config_schema, validation,
                     devices, foxglove*, mcap_check, preempt}
  1 stage 1          data_pipeline                     human motion -> human_motion.mcap
  2 stage 2          trackrl.predictor                 Π_h -> predictor.mcap
  3 stage 3, env     envs                              the batched mujoco-warp env
  4 stage 3, learn   runners                           PPO, baselines, retargeting, run.mcap, reports
  5 entry points     trackrl.{run, play, report, retarget}, trackrl.predictor.train, data_pipeline.__main__
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("trackrl", "data_pipeline", "envs", "runners")
ENTRY_POINTS = {"trackrl.run", "trackrl.play", "trackrl.report", "trackrl.retarget", "trackrl.predictor.train",
                "data_pipeline.__main__"}
# (floor, stage) of a module by its longest matching prefix; stage None: not a stage (foundations, entry points)
PREFIXES = {"trackrl": (0, None), "data_pipeline": (1, 1), "trackrl.predictor": (2, 2), "envs": (3, 3),
            "runners": (4, 3)}
# what a later stage may import of an earlier one: the package's public API and its artifact schema
CONTRACTS = {1: {"data_pipeline", "data_pipeline.schema"}, 2: {"trackrl.predictor", "trackrl.predictor.artifact"}}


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
    if name in ENTRY_POINTS:
        return 5, None
    best = max((p for p in PREFIXES if name == p or name.startswith(p + ".")), key=len)
    return PREFIXES[best]


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    src = sources()
    return {name: imports(name, path, set(src)) for name, path in src.items()}


def test_every_module_has_a_floor(graph):
    assert {"trackrl.errors", "data_pipeline.build", "trackrl.predictor.fit", "envs.env", "runners.train"} <= set(graph)
    assert {place(m)[0] for m in graph} == {0, 1, 2, 3, 4, 5}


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
    assert not [(m, d) for m, deps in graph.items() for d in deps if d in ENTRY_POINTS]
    long = {m: n for m in ENTRY_POINTS if (n := len(sources()[m].read_text().splitlines())) > 60}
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
    found = imports("trackrl.errors", mod, {"trackrl.errors", "trackrl.stage", "runners.train"})
    assert found == {"trackrl.stage", "runners.train"}
    assert place("runners.train")[0] - place("trackrl.errors")[0] == 4
    assert place("trackrl.predictor.fit") == (2, 2) and place("trackrl.predictor.train") == (5, None)


def test_console_scripts_name_the_entry_points():
    import importlib
    import tomllib

    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert {"trackrl-run", "trackrl-play", "trackrl-report", "trackrl-predictor", "trackrl-data"} <= set(scripts)
    for name, target in scripts.items():
        module, _, attr = target.partition(":")
        assert module in ENTRY_POINTS and callable(getattr(importlib.import_module(module), attr)), name
