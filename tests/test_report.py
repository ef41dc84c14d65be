"""trackrl.report on hand-made run.mcap files: table numbers, curves, failed/incomplete runs, bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from runners.run_artifact import ITERATION_SCHEMA, write_run_artifact
from trackrl_core.artifacts import ArtifactWriter
from trackrl_core.errors import DataError
from runners.report import curves, load_run, method_of, write_report
from runners.saved_config import OLD_TRACKING_TERM
from trackrl.report import main

TASK = {"name": "grasp_lift", "task_terms": {"goal_progress": {"func": "envs.rewards:GoalProgress", "weight": 2000.0}},
        "dense_terms": {"lift": {"func": "envs.rewards:lift_height", "weight": 20.0}}}
REWARDS = {"ours": {"task_terms": TASK["task_terms"], "terms": {"track": {"func": OLD_TRACKING_TERM}}},   # no method: old
           "dense": {"task_terms": TASK["dense_terms"], "terms": {}},
           "task": {"task_terms": TASK["task_terms"], "terms": {}},
           "amp": {"method": "amp", "task_terms": TASK["task_terms"], "terms": {}}}


def fake_run(folder: Path, method: str, seed: int, success: list, robot: str = "allegro") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / ".hydra").mkdir(exist_ok=True)
    (folder / ".hydra" / "config.yaml").write_text("seed: 0\n")
    config = {"task": TASK, "robot": {"name": robot}, "reward": REWARDS[method], "seed": seed}
    curves = [{"iteration": i, "agent_steps": (i + 1) * 640, "success_rate": s} for i, s in enumerate(success)]
    return write_run_artifact(folder / "run.mcap", config=config, upstream={}, curves=curves,
                              summary={"iterations": len(success)}, eval_arrays=None,
                              eval_summary={"success_rate": 0.5}, actor_blob={"x": 1}, onnx_path=None)


@pytest.fixture()
def sweep(tmp_path) -> Path:
    s = tmp_path / "sweep"
    # 10 iterations each: the final success is the last 10% = the last iteration
    fake_run(s / "0-ours-seed0", "ours", 0, [0.0] * 9 + [0.8])
    fake_run(s / "1-ours-seed1", "ours", 1, [0.1] * 9 + [0.6])
    fake_run(s / "2-task-seed0", "task", 0, [None] * 10)                 # no episode ended: eval's 0.5
    fake_run(s / "3-dense-seed0", "dense", 0, [0.2] * 10, robot="xhand")
    return s


def test_method_inference():
    """Runs written before the presets carried ``method`` (the fakes above, but amp) are told by their terms."""
    for m, r in REWARDS.items():
        assert method_of({"task": TASK, "reward": r}) == m


def test_every_reward_preset_names_its_method():
    from trackrl_core.stage import CONF_DIR, compose, to_dict

    presets = sorted(p.stem for p in (CONF_DIR / "reward").glob("*.yaml"))
    for preset in presets:
        config = to_dict(compose("run", [f"reward={preset}"]))
        assert config["reward"]["method"] == preset and method_of(config) == preset


def test_table_curves_and_png(sweep):
    rep = write_report(sweep)
    assert len(rep.runs) == 4 and rep.failed == []
    assert "| Ours (r_track + λ·r_task) | 0.700 ± 0.100 (n=2) | – |" in rep.table
    assert "| PPO-TaskReward | 0.500 ± 0.000 (n=1) | – |" in rep.table
    assert "| PPO-DenseReward | – | 0.200 ± 0.000 (n=1) |" in rep.table
    assert "grasp_lift · allegro" in rep.table and "grasp_lift · xhand" in rep.table
    assert rep.png.stat().st_size > 10_000 and rep.png.read_bytes()[:4] == b"\x89PNG"
    md = rep.markdown.read_text()
    assert rep.table in md and "0-ours-seed0" in md
    x, mu, sd = curves(rep.groups[("grasp_lift", "allegro")]["ours"])
    assert np.allclose(x, 640 * np.arange(1, 11)) and mu[-1] == pytest.approx(0.7) and sd[-1] == pytest.approx(0.1)
    assert mu[0] == pytest.approx(0.05)


def test_failed_and_incomplete_runs_are_listed(sweep):
    crashed = sweep / "4-amp-seed0"
    (crashed / ".hydra").mkdir(parents=True)
    (crashed / ".hydra" / "config.yaml").write_text("seed: 0\n")
    (crashed / "model_3.pt").write_bytes(b"")
    (crashed / "run.log").write_text("[trackrl] starting\ntrackrl: error: the policy produced NaN actions\n")
    good = fake_run(sweep / "5-amp-seed1", "amp", 1, [0.3] * 10)
    truncated = sweep / "6-amp-seed2"
    truncated.mkdir()
    (truncated / "run.mcap").write_bytes(good.read_bytes()[:-100])
    other = sweep / "7-amp-seed3"
    with ArtifactWriter(other / "run.mcap", stage="run", schema_version=2, config={}) as w:
        w.write("/train/iteration", {"iteration": 0}, schema=ITERATION_SCHEMA)
    rep = write_report(sweep)
    reasons = {f.run_dir.name: f.reason for f in rep.failed}
    assert set(reasons) == {"4-amp-seed0", "6-amp-seed2", "7-amp-seed3"}
    assert "no run.mcap" in reasons["4-amp-seed0"] and "model_3.pt" in reasons["4-amp-seed0"]
    assert "NaN actions" in reasons["4-amp-seed0"]
    assert "truncated" in reasons["6-amp-seed2"]
    assert "schema version 2" in reasons["7-amp-seed3"]
    assert "| AMP | 0.300 ± 0.000 (n=1) | – |" in rep.table                  # partial sweep still reported
    md = rep.markdown.read_text()
    assert all(name in md for name in reasons)


def test_empty_sweep_and_missing_folder(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="no runs found"):
        write_report(tmp_path / "empty")
    assert main([str(tmp_path / "empty")]) == 2
    assert "no runs found" in capsys.readouterr().err
    with pytest.raises(DataError, match="not a folder"):
        write_report(tmp_path / "nope")
    (tmp_path / "report.md").write_text("mine")                    # --out names an existing file
    assert main([str(tmp_path / "empty"), "--out", str(tmp_path / "report.md")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out=" in err and "is an existing file, not a folder" in err


def test_cli_writes_the_report(sweep, capsys):
    assert main([str(sweep), "--out", str(sweep / "out")]) == 0
    assert (sweep / "out" / "success.png").exists() and (sweep / "out" / "summary.json").exists()
    assert "PPO-DenseReward" in capsys.readouterr().out
    run = load_run(sweep / "0-ours-seed0")
    assert (run.method, run.seed, run.iterations, run.final) == ("ours", 0, 10, pytest.approx(0.8))
