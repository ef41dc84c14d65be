"""A task is one module plus one yaml: a test-only task (tests/tasks/push_brick.py +
tests/conf/task/push_brick.yaml), on Hydra's search path, trains with PPO without any shared file
naming it, and brings its own observation, termination and reward terms and its own keys' rules."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from envs.observations import policy_layout
from runners.export import onnx_metadata
from runners.train import train
from tests.test_run import SMALL_RUN
from trackrl_core.artifacts import Artifact
from trackrl_core.config_schema import STAGE3
from trackrl_core.errors import ConfigError
from trackrl_core.stage import compose
from trackrl_core.validation import validate

torch.set_num_threads(1)
TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
TASK = ["hydra.searchpath=[file://" + str(TESTS / "conf") + "]", "task=push_brick"]


def test_no_shared_file_names_the_test_task():
    shared = [p for d in ("conf", "envs", "runners", "trackrl", "data_pipeline") for p in (ROOT / d).rglob("*")
              if p.is_file() and p.suffix in (".py", ".yaml")]
    assert shared and not [p for p in shared if "push_brick" in p.read_text()]


def test_the_test_task_trains_two_iterations(tmp_path):
    cfg = compose("run", TASK + SMALL_RUN + ["reward=dense", "agent.max_iterations=2"])
    result = train(cfg, run_dir=tmp_path)
    assert result.iterations == 2 and len(result.curves) == 2
    art = Artifact(result.artifact)
    assert art.meta.config["task"]["name"] == "push_brick"
    rows = list(art.messages("/train/iteration"))
    assert [r["iteration"] for r in rows] == [0, 1]
    policy = onnx_metadata(result.onnx)["observation_layout"]["policy"]
    assert policy[-1]["name"] == "goal" and policy[-1]["size"] == 3     # the deployed actor sees the goal


def test_its_terms_reach_the_env():
    from envs.env import TrackEnv

    env = TrackEnv(compose("env", TASK + ["num_envs=2", "reward=dense"]))
    assert policy_layout(env)[-1] == ("goal", 3, "m, table frame")
    assert torch.equal(env.get_observations()["policy"][:, -3:], env.task.goal_pos)
    assert env.terminations.names == ["off_table", "lifted"]
    assert "Episode/fail_lifted" in env._log and "closeness" in env.rewards.names
    env.qpos[0, env.task.qadr[0] + 2] += 0.3          # world 0's brick in the air
    _, _, dones, extras = env.step(torch.zeros(2, env.num_actions))
    assert dones.tolist() == [True, False]             # a lifted brick ends the episode: the task's own term
    assert float(extras["log"]["Episode/fail_lifted"]) == 1.0


@pytest.mark.parametrize("override, message", [
    ("task.goal_offset_low=[0.2,0.0]", r"task.goal_offset_low=\[0.2, 0.0\]: expected <= task.goal_offset_high"),
    ("~task.goal_offset_high", r"task.goal_offset_high: missing .*tests/tasks/push_brick.py.*task=push_brick"),
])
def test_its_own_keys_are_checked_before_any_work(override, message):
    with pytest.raises(ConfigError, match=message):
        validate(compose("run", TASK + [override]), STAGE3, probe=False)
