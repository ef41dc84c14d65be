"""A robot is one module plus one yaml: a test-only robot (tests/robots/pinch_gripper.py +
tests/conf/robot/pinch_gripper.yaml), on Hydra's search path, builds the env and trains with PPO
without any shared file naming it, and declares its own key's rule in its module (``KEYS``)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import torch

from envs.robots import known_robots, load_robot
from runners.export import onnx_metadata
from runners.train import train
from tests.test_run import SMALL_RUN
from trackrl_core.artifacts import Artifact
from trackrl_core.config_schema import STAGE3
from trackrl_core.errors import ConfigError
from trackrl_core.stage import compose, to_dict
from trackrl_core.validation import validate

torch.set_num_threads(1)
TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
NAME = "pinch_gripper"
ROBOT = ["hydra.searchpath=[file://" + str(TESTS / "conf") + "]", f"robot={NAME}"]


def test_no_file_outside_tests_names_the_test_robot():
    listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    files = [ROOT / f for f in listed.stdout.splitlines()] if listed.returncode == 0 else [
        p for d in ("conf", "envs", "runners", "trackrl", "data_pipeline", "benchmarks", "docs") for p in (ROOT / d).rglob("*")]
    shared = [p for p in files if p.is_file() and not p.relative_to(ROOT).parts[0] == "tests"
              and p.suffix in (".py", ".yaml", ".md", ".toml", ".sh", ".json", "")]
    assert len(shared) > 50 and not [p for p in shared if NAME in p.read_text(errors="ignore")]
    assert NAME not in known_robots()          # not a built-in: the registry finds it by its yaml's module


def test_the_test_robot_trains_two_iterations(tmp_path):
    cfg = compose("run", ROBOT + SMALL_RUN + ["reward=dense", "agent.max_iterations=2"])
    result = train(cfg, run_dir=tmp_path)
    assert result.iterations == 2 and len(result.curves) == 2
    art = Artifact(result.artifact)
    assert art.meta.config["robot"]["name"] == NAME
    assert [r["iteration"] for r in art.messages("/train/iteration")] == [0, 1]
    meta = onnx_metadata(result.onnx)
    assert meta["actuator_names"][7:] == ["left_j1", "left_j2", "right_j1", "right_j2"]   # the deployed actor drives it


def test_its_env_steps_its_fingertips():
    from envs.env import TrackEnv

    env = TrackEnv(compose("env", ROBOT + ["num_envs=2", "reward=dense"]))
    assert env.robot.module == f"tests.robots.{NAME}" and env.num_actions == 11
    before = env.keypoints.clone()
    close = torch.zeros(2, env.num_actions)
    close[:, 7:] = 1.0                                  # every finger joint to its curled end
    for _ in range(5):
        env.step(close)
    moved = torch.linalg.norm(env.keypoints - before, dim=-1)   # [N, 5]: thumb = right tip, the rest the left
    assert (moved[:, :2] > 0.01).all()
    gap = torch.linalg.norm(env.keypoints[:, 0] - env.keypoints[:, 1], dim=-1)
    assert (gap < torch.linalg.norm(before[:, 0] - before[:, 1], dim=-1)).all()   # the fingers curl towards each other


@pytest.mark.parametrize("override, message", [
    ("robot.jaw_width=-0.1", r"robot.jaw_width=-0.1: expected a finite number > 0"),     # its own key, its own rule
    ("~robot.jaw_width", r"robot.jaw_width: missing .*tests/robots/pinch_gripper.py.*robot=pinch_gripper"),
    ("robot.hand_gains.kp=abc", r"robot.hand_gains.kp='abc': expected a finite number >= 0"),   # a shared rule
    ("robot.module=tests.robots.nope", r"robot.module='tests.robots.nope': does not import"),
])
def test_its_keys_are_checked_at_compose_time_and_by_the_registry(override, message):
    cfg = compose("run", ROBOT + [override])
    with pytest.raises(ConfigError, match=message) as e:
        validate(cfg, STAGE3, probe=False)
    assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match=message):
        load_robot(to_dict(cfg)["robot"])


def test_a_bad_value_of_its_own_key_stops_the_run_before_any_work(tmp_path, monkeypatch):
    import runners.train

    art, built = tmp_path / "art", []
    monkeypatch.setattr(runners.train, "build_stage3", lambda *a, **k: built.append(a) or pytest.fail("built"))
    with pytest.raises(ConfigError, match="robot.jaw_width=0: expected a finite number > 0"):
        train(compose("run", ROBOT + ["scale=smoke", f"artifacts_dir={art}", "robot.jaw_width=0"]), run_dir=tmp_path / "run")
    assert built == [] and not list(art.rglob("*.mcap"))   # no stage 1-2 built, no env
