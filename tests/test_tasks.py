"""Success and failure rules on scripted states, the task registry, and bad input."""

import mujoco_warp as mjw
import pytest
import torch
import warp as wp

from envs.env import make_env
from envs.tasks.registry import known_tasks
from trackrl_core.errors import ConfigError

torch.set_num_threads(1)
N = 2
_ENVS = {}


def get_env(task):
    if task not in _ENVS:
        _ENVS[task] = make_env([f"task={task}", "robot=allegro", f"num_envs={N}"])
    return _ENVS[task]


def settle(env):
    """Recompute kinematics for written qpos (no physics), then the task's rules."""
    with wp.ScopedDevice(env.wp_device):
        mjw.fwd_kinematics(env.m, env.d)
    env._update_keypoints()
    env.task.update(env)


def failures(env) -> dict:
    """{name: bool [N]} of the task's termination terms (its yaml's ``terminations``)."""
    return dict(zip(env.terminations.names, env.terminations.compute()))


def test_registry_lists_the_four_tasks():
    assert set(known_tasks()) >= {"grasp_lift", "grasp_lift_clutter", "lift_throw", "cabinet"}


@pytest.mark.parametrize("task", ["grasp_lift", "grasp_lift_clutter"])
def test_hold_at_goal_succeeds_off_table_fails(task):
    env = get_env(task)
    env.reset_all()
    t = env.task
    a = t.qadr[0]
    shift = t.goal_pos[0] - t.target_pos[0]
    env.qpos[0, a:a + 3] += shift           # world 0: target COM at the goal
    env.qpos[1, t.qadr[-1]] = 0.8           # world 1: an object beyond the table edge (x > 0.5)
    for i in range(t.hold_steps):
        settle(env)
        assert bool(t.near_goal[0]) and bool(t.lifted[0])
        assert bool(t.success[0]) == (i == t.hold_steps - 1)
        assert failures(env)["off_table"].tolist() == [False, True] and not t.success[1]


def test_distractor_lift_does_not_count():
    env = get_env("grasp_lift_clutter")
    env.reset_all()
    t = env.task
    env.qpos[0, t.qadr[1] + 2] += 0.4       # lift distractor 1 in world 0
    settle(env)
    assert not t.lifted[0] and not t.near_goal[0]
    assert env.goal_label[0] == t.labels[t.choice[0, 0]]


def test_throw_success_when_resting_in_bin():
    env = get_env("lift_throw")
    env.reset_all()
    t = env.task
    a = t.qadr[0]
    env.qpos[0, a:a + 2] += t.bin_pos[0, :2] - t.target_pos[0, :2]
    env.qpos[0, a + 2] += 0.01
    for _ in range(t.hold_steps):
        settle(env)
    assert bool(t.success[0]) and not bool(t.success[1])
    env.qpos[0, a] += 2.0                    # far off the table, not in the bin: a failure
    settle(env)
    assert failures(env)["off_table"].tolist() == [True, False]


def test_throw_policy_sees_the_bin_and_only_the_cabinet_critic_sees_a_drawer():
    from envs.observations import critic_state, observation_sizes, policy_layout

    env = get_env("lift_throw")
    env.reset_all()
    assert policy_layout(env)[-1] == ("bin_pos", 3, "m, table frame: the bin's centre")
    assert torch.equal(env.get_observations()["policy"][:, -3:], env.task.bin_pos)
    assert env.task.bin_pos[0, :2].tolist() != env.task.bin_pos[1, :2].tolist()   # drawn per world
    memory = critic_state(env).shape[1]   # what the reward remembers, after the task's own terms
    assert observation_sizes(env)["critic"] == 13 + 8 + memory and not hasattr(env.task, "drawer_state")
    cabinet = get_env("cabinet")
    cabinet.reset_all()
    critic = cabinet.get_observations()["critic"]
    memory = critic_state(cabinet).shape[1]
    assert critic.shape[1] == observation_sizes(cabinet)["critic"] == 13 + 8 + 2 + memory
    assert torch.equal(critic[:, 21:23], cabinet.task.drawer_state) and cabinet.terminations.names == []


def test_cabinet_open_beyond_limit_for_ten_steps():
    env = get_env("cabinet")
    env.reset_all()
    t = env.task
    assert t.hold_steps == 10
    env.qpos[0, t.qadr] = 0.33
    env.qpos[1, t.qadr] = 0.31
    for i in range(10):
        settle(env)
        assert bool(t.success[0]) == (i == 9) and not bool(t.success[1])
    assert t.drawer_opening[0] == pytest.approx(0.33)


@pytest.mark.parametrize("override,match", [
    ("task.module=envs.tasks.nope", "does not import.*built-in tasks: .*grasp_lift"),
    ("+task.observations.policy.x={func: 'envs.tasks.lift_throw:bin_position'}", "unit"),
    ("task.terminations.off_table.func=envs.tasks.base:no_such_term", "cannot import term func"),
    ("task.objects=[999_rubber_duck]", "valid objects: 002_master_chef_can"),
    ("task.objects=[]", "empty"),
    ("~task.collision", r"task.collision: missing .*conf/task/_objects.yaml holds it"),         # a shared key
    ("~task.goal_height", r"task.goal_height: missing .*envs/tasks/grasp_lift.py.*task=grasp_lift"),   # its own
    ("num_envs=0", "at least one world"),
    ("device=cuda:3", "CUDA|device"),
    ("device=tpu", "not a device"),
])
def test_bad_input_is_one_clear_config_error(override, match):
    with pytest.raises(ConfigError, match=match):
        make_env([override, "num_envs=2"] if not override.startswith("num_envs") else [override])


def test_object_without_mesh(monkeypatch):
    from envs.tasks import scene
    from trackrl_core.errors import DataError

    def no_mesh(name, models_dir=None):
        raise DataError(f"no mesh for object '{name}'")
    monkeypatch.setattr(scene, "load_mesh", no_mesh)
    with pytest.raises(ConfigError, match="has no usable mesh"):
        scene.object_assets(["061_foam_brick"])


def test_clutter_cloud_order_is_a_permutation_of_the_slots():
    env = get_env("grasp_lift_clutter")
    env.reset_all()
    cloud = env.get_observations()["cloud"].reshape(N, 3, 100, 3)
    for w in range(N):
        order = env.task.cloud_order[w]
        assert sorted(order.tolist()) == [0, 1, 2]
        assert torch.equal(cloud[w], env.object_clouds[w, order])
