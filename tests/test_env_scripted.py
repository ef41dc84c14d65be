"""A scripted grasp (the robots helper's envs/robots/scripted.py plan, lifted on to the goal height)
succeeds on grasp_lift through the env's own action interface: the task's success rule fires."""


import numpy as np
import pytest
import torch

from envs.env import make_env
from envs.grasp_check import scripted_action
from envs.robots import known_robots, scripted

torch.set_num_threads(1)


def scripted_actions(env, keys, step):
    """Actions reproducing the planned servo targets: arm deltas (clipped), absolute hand targets."""
    return scripted_action(keys, (step + 1) * env.control_dt, env.arm_target, env.ctrl_low,
                           env.ctrl_high, env.robot.arm_speed, env.control_dt)


def grasp_plan(env, grasp):
    r, com = env.robot, env.task.target_pos[0].numpy()
    keys = scripted.plan(r, grasp, env.mj_model, box_xy=com[:2])[:-1]
    t_lift, up, h_close = keys[-1]
    goal = np.array([com[0], com[1], env.task.goal_height - 0.01]) + np.asarray(grasp["palm_offset"])
    up2 = scripted.palm_ik(r, goal, q_start=up)
    return keys + [(t_lift + 1.5, up2, h_close), (60.0, up2, h_close)]


@pytest.mark.parametrize("robot", ["allegro"])
def test_scripted_grasp_succeeds_on_grasp_lift(robot):
    assert robot in known_robots()
    env = make_env([f"robot={robot}", "task=grasp_lift", "num_envs=1", "task.objects=[061_foam_brick]",
                    "task.spawn_low=[0.0,0.0]", "task.spawn_high=[0.0,0.0]", "task.yaw_range=[0.0,0.0]",
                    "task.randomize.arm_noise=0.0", "robot.arm_speed=2.0"])   # the plan's arm timing
    grasp = env.robot.box_grasp
    keys = grasp_plan(env, grasp)
    for i in range(250):
        obs, rew, done, extras = env.step(scripted_actions(env, keys, i))
        if done[0]:
            break
    assert done[0] and not extras["time_outs"][0]
    assert extras["log"]["Episode/success"].item() == 1.0
    assert 100 < i < 250 and extras["log"]["Episode/length"].item() == i + 1
