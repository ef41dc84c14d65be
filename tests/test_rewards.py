"""Reward terms against hand-computed values on scripted states (no simulation needed)."""

from types import SimpleNamespace

import pytest
import torch

from envs import rewards
from envs.tasks import cabinet
from trackrl_core.errors import ConfigError

torch.set_num_threads(1)


def fake_env(n=3):
    task = SimpleNamespace(
        goal_dist=torch.tensor([0.30, 0.30, 0.30]), lifted=torch.tensor([True, True, False]),
        target_pos=torch.tensor([[0, 0, 0.05], [0, 0, 0.20], [0, 0, 0.02]]),
        target_init_pos=torch.tensor([[0, 0, 0.02], [0, 0, 0.02], [0, 0, 0.02]]),
        near_goal=torch.tensor([True, False, False]), drawer_opening=torch.tensor([0.1, 0.32, 0.4]),
        fingertip_dist=torch.full((n, 5), 0.2))
    qv = torch.tensor([[1.0, -2.0, 0.5, 0.0], [0.0, 0.0, 0.0, 3.0], [0.0, 0.0, 0.0, 0.0]])
    return SimpleNamespace(task=task, num_envs=n, device=torch.device("cpu"),
                           keypoint_rewarded=torch.tensor([True, True, True, False, True]),
                           joint_speed=lambda part: qv[:, :2] if part == "arm" else qv[:, 2:])


def test_goal_progress_only_when_lifted_and_approaching():
    env = fake_env()
    term = rewards.GoalProgress(env)
    env.task.goal_dist = torch.tensor([0.25, 0.35, 0.20])  # closer, farther, closer-but-not-lifted
    assert torch.allclose(term(env), torch.tensor([0.05, 0.0, 0.0]))
    env.task.goal_dist = torch.tensor([0.20, 0.30, 0.20])  # d_{t-1} is the previous step's distance
    assert torch.allclose(term(env), torch.tensor([0.05, 0.05, 0.0]))


def test_goal_delta_uses_best_so_far():
    env = fake_env()
    term = rewards.GoalDelta(env)
    env.task.goal_dist = torch.tensor([0.20, 0.40, 0.10])
    assert torch.allclose(term(env), torch.tensor([0.10, 0.0, 0.0]))
    env.task.goal_dist = torch.tensor([0.25, 0.35, 0.10])  # moving away from the best: nothing
    assert torch.allclose(term(env), torch.tensor([0.0, 0.0, 0.0]))


def test_fingertip_delta_sums_rewarded_tips_before_lift():
    env = fake_env()
    env.task.lifted = torch.tensor([False, True, False])
    term = rewards.FingertipDelta(env)
    env.task.fingertip_dist = torch.full((3, 5), 0.15)
    # 4 rewarded tips x 0.05 improvement, world 1 lifted -> 0, world 2 -> 0.2
    assert torch.allclose(term(env), torch.tensor([0.2, 0.0, 0.2]))
    term.reset(torch.tensor([0]))
    assert torch.allclose(term.last[0], torch.full((5,), 0.15))


def test_lift_height_and_bonus():
    env = fake_env()
    # clip(0.05 + z - z0, 0, 0.5) * not lifted: world 2 (not lifted, at rest) -> 0.05
    assert torch.allclose(rewards.lift_height(env), torch.tensor([0.0, 0.0, 0.05]))
    bonus = rewards.LiftBonus(env, threshold=0.15)  # world 1 is already above at construction
    env.task.target_pos[0, 2] = 0.20
    assert torch.allclose(bonus(env), torch.tensor([1.0, 0.0, 0.0]))
    assert torch.allclose(bonus(env), torch.zeros(3))  # one-time


def test_drawer_open_energy_handle_near_goal():
    env = fake_env()
    assert torch.allclose(cabinet.drawer_open(env, limit=0.32, bonus=1.0), torch.tensor([0.1, 0.64, 0.8]))
    assert torch.allclose(rewards.joint_speed_l1(env, part="arm"), torch.tensor([3.0, 0.0, 0.0]))
    assert torch.allclose(rewards.joint_speed_l1(env, part="hand"), torch.tensor([0.5, 3.0, 0.0]))
    assert torch.allclose(rewards.near_goal(env), torch.tensor([1.0, 0.0, 0.0]))
    env.task.fingertip_dist[0, :2] = 0.01
    assert torch.allclose(cabinet.handle_grasp(env, radius=0.05), torch.tensor([0.5, 0.0, 0.0]))
    op = cabinet.OpeningProgress(env)
    env.task.drawer_opening = torch.tensor([0.15, 0.30, 0.4])
    assert torch.allclose(op(env), torch.tensor([0.05, 0.0, 0.0]))


def test_manager_weights_logs_and_errors():
    env = fake_env()
    cfg = {"scale": 0.5,
           "task_terms": {"near": {"func": "envs.rewards:near_goal", "weight": 10.0}},
           "terms": {"arm": {"func": "envs.rewards:joint_speed_l1", "weight": -1.0, "params": {"part": "arm"}}}}
    mgr = rewards.RewardManager(env, cfg)
    r = mgr.compute(torch.tensor([True, True, False]))
    assert torch.allclose(r, torch.tensor([0.5 * (10 - 3.0), 0.0, 0.0]))
    log = mgr.reset(torch.tensor([0]))
    assert log["Episode_Reward/near"].item() == pytest.approx(5.0)
    with pytest.raises(ConfigError, match="cannot import"):
        rewards.RewardManager(env, {"scale": 1.0, "terms": {"x": {"func": "envs.rewards:nope", "weight": 1}}})
    with pytest.raises(ConfigError, match="bad params"):
        rewards.RewardManager(env, {"scale": 1.0, "terms": {"x": {"func": "envs.rewards:near_goal", "weight": 1,
                                                    "params": {"zz": 1}}}})
    with pytest.raises(ConfigError, match="no terms"):
        rewards.RewardManager(env, {"scale": 1.0, "terms": {}})


def test_task_weight_weighs_the_task_terms_group_only():
    # reward = scale * (sum_terms w * term + λ * sum_task_terms w * term); a name in `terms` overrides
    # the task's term of that name and is not weighed by λ
    env = fake_env()
    near = {"func": "envs.rewards:near_goal", "weight": 10.0}                    # [1, 0, 0]
    arm = {"func": "envs.rewards:joint_speed_l1", "weight": -1.0, "params": {"part": "arm"}}   # [3, 0, 0]
    cfg = {"scale": 0.5, "task_weight": 0.25, "task_terms": {"near": near, "arm": arm}, "terms": {}}
    valid = torch.ones(3, dtype=torch.bool)
    mgr = rewards.RewardManager(env, cfg)
    assert mgr.weights == [2.5, -0.25]
    assert torch.allclose(mgr.compute(valid), torch.tensor([0.5 * 0.25 * (10 - 3.0), 0.0, 0.0]))
    mgr = rewards.RewardManager(env, {**cfg, "terms": {"arm": arm}})
    assert mgr.names == ["near", "arm"] and mgr.weights == [2.5, -1.0]
    assert torch.allclose(mgr.compute(valid), torch.tensor([0.5 * (0.25 * 10 - 3.0), 0.0, 0.0]))
    assert rewards.RewardManager(env, {**cfg, "task_weight": 1.0}).weights == [10.0, -1.0]
