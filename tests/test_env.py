"""TrackEnv: every task x registered robot builds, resets and runs; resets by mask and NaN isolation.

Envs are built once per (task, robot) for the module (warp compiles once per process)."""

import pytest
import torch

from envs.env import make_env
from envs.observations import observation_sizes
from envs.robots import known_robots, load_robot
from envs.robots.registry import robot_config
from envs.tasks.registry import known_tasks
from trackrl_core.errors import ConfigError

torch.set_num_threads(1)
N = 4


def default_robots():
    """Registered robots that load from their yaml alone (``custom`` needs a user's MJCF path)."""
    out = []
    for name in known_robots():
        try:
            load_robot(robot_config(name))
        except ConfigError:
            continue
        out.append(name)
    return out


ROBOTS = default_robots()
assert "allegro" in ROBOTS, ROBOTS
_ENVS = {}


def get_env(task, robot, extra=()):
    key = (task, robot, tuple(extra))
    if key not in _ENVS:
        _ENVS[key] = make_env([f"task={task}", f"robot={robot}", f"num_envs={N}", "episode_length=30", *extra])
    return _ENVS[key]


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("task", known_tasks())
def test_task_builds_resets_and_runs(task, robot):
    env = get_env(task, robot)
    sizes = observation_sizes(env)
    obs = env.get_observations()
    assert set(obs.keys()) == {"policy", "cloud", "critic"}
    for k, v in obs.items():
        assert v.shape == (N, sizes[k]) and torch.isfinite(v).all(), k
    assert sizes["cloud"] == env.task.num_objects * 100 * 3
    assert env.keypoints.shape == (N, 5, 3) and env.keypoint_rewarded.shape == (5,)
    assert env.object_clouds.shape == (N, env.task.num_objects, 100, 3)
    gen = torch.Generator().manual_seed(0)
    seen = set()
    for _ in range(50):
        obs, rew, dones, extras = env.step(torch.rand(N, env.num_actions, generator=gen) * 2 - 1)
        assert rew.shape == (N,) and torch.isfinite(rew).all()
        assert dones.dtype == torch.bool and extras["time_outs"].shape == (N,)
        for k, v in obs.items():
            assert v.shape == (N, sizes[k]) and torch.isfinite(v).all(), k
        # episode outcomes only on steps where an episode ended (no stale values for the logger's mean)
        assert ("Episode/success" in extras["log"]) == bool(dones.any())
        assert 0 <= float(extras["log"]["Metrics/closest_fingertip_m"]) < 2
        seen |= set(extras["log"])
    assert "Episode/success" in seen and any(k.startswith("Episode_Reward/") for k in seen)
    assert (env.episode_length_buf > 0).any()


def test_reset_by_mask_touches_only_those_worlds():
    env = get_env("grasp_lift", ROBOTS[0])
    for _ in range(3):
        env.step(torch.zeros(N, env.num_actions))
    before = env.qpos.clone(), env.qvel.clone(), env.ctrl.clone(), env.episode_length_buf.clone()
    seen = []
    env.on_reset(lambda ids: seen.append(ids.tolist()))
    env._reset(torch.tensor([1]))
    keep = torch.tensor([0, 2, 3])
    for b, now in zip(before, (env.qpos, env.qvel, env.ctrl, env.episode_length_buf)):
        assert torch.equal(b[keep], now[keep])
    assert env.episode_length_buf[1] == 0 and seen[-1] == [1]
    assert not torch.equal(before[0][1], env.qpos[1])  # a new object pose was drawn
    env._callbacks.clear()


def test_nan_in_one_world_resets_only_it():
    robot = ROBOTS[0]
    a = get_env("grasp_lift", robot, ("seed=7",))
    b = get_env("grasp_lift", robot, ("seed=7", "+tag=b"))
    assert torch.equal(a.qpos, b.qpos)
    b.qpos[2, 0] = float("nan")
    zero = torch.zeros(N, a.num_actions)
    for i in range(5):
        oa, ra, da, _ = a.step(zero)
        ob, rb, db, eb = b.step(zero)
        if i == 0:
            assert db.tolist() == [False, False, True, False]
            assert eb["log"]["Episode/nonfinite_resets"].item() == 1 and rb[2] == 0
        assert torch.isfinite(ob["policy"]).all() and torch.isfinite(rb).all()
    keep = torch.tensor([0, 1, 3])
    assert torch.equal(a.qpos[keep], b.qpos[keep]) and torch.equal(ra[keep], rb[keep])
    assert torch.isfinite(b.qpos).all() and b.episode_length_buf[2] == 4
