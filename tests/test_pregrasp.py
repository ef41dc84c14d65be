"""Reset-time options. The curriculum of pre-grasp starts (envs/pregrasp.py): a start is where the
scripted grasp's descent ends, a scripted close-and-lift from one lifts the object, the fraction
anneals with success, and tasks without objects refuse it. Arm reset noise as a fraction of each
joint's range."""

from __future__ import annotations

import pytest
import torch

from envs import grasp_check as gc
from envs.env import make_env
from trackrl_core.errors import ConfigError

torch.set_num_threads(1)
OBJ = "005_tomato_soup_can"


def test_a_pregrasp_start_is_the_grasps_descent_and_closing_lifts_the_object():
    env = make_env(["task=grasp_lift", "reward=dense", "num_envs=1", "task.pregrasp.fraction=1.0",
                    f"task.objects=[{OBJ}]", "task.randomize.arm_noise=0", f"robot.arm_speed={gc.PLAN_ARM_SPEED}"])
    assert bool(env.pregrasp.started[0])
    w = gc.WarpWorld(env)
    keys = gc.plan(env.robot, gc.load_grasps("allegro")[OBJ], env.mj_model, gc.object_box(w.model, w.data))
    t = dict(gc.PHASES)
    assert torch.allclose(env.arm_target[0], torch.as_tensor(keys[3][1], dtype=torch.float32), atol=1e-5)
    time, z0 = t["descend"], env.task.object_pos[0, 0, 2].item()
    lifted = False
    for _ in range(int((t["lift"] - t["descend"]) / env.control_dt)):
        env.step(gc.scripted_action(keys, time, env.arm_target[0], env.ctrl_low, env.ctrl_high,
                                    gc.PLAN_ARM_SPEED, env.control_dt))
        time += env.control_dt
        lifted |= bool(env.task.lifted[0])
    assert lifted and env.task.object_pos[0, 0, 2].item() - z0 > env.task.lift_height


def test_home_starts_by_default_and_the_fraction_anneals_with_home_success():
    assert make_env(["task=grasp_lift", "reward=task", "num_envs=2"]).pregrasp is None
    env = make_env(["task=grasp_lift", "reward=task", "num_envs=8", "task.pregrasp.fraction=0.5",
                    "task.pregrasp.anneal_success=0.4", "task.pregrasp.ema=1.0"])
    pg = env.pregrasp
    assert pg.fraction == 0.5
    pg.started[:] = False
    log = pg.episodes_ended(torch.arange(8), torch.tensor([True, False] * 4))   # home success 0.5 >= 0.4
    assert pg.fraction == 0.0 and float(log["Episode/success_home"]) == 0.5
    env.reset_all()
    assert not pg.started.any()


def test_a_task_without_objects_refuses_pregrasp_starts():
    with pytest.raises(ConfigError, match="pregrasp"):
        make_env(["task=cabinet", "reward=task", "num_envs=1", "+task.pregrasp.fraction=1.0",
                  "+task.pregrasp.anneal_success=null", "+task.pregrasp.ema=0.05"])


def test_arm_reset_noise_as_a_fraction_of_each_joints_range():
    env = make_env(["task=grasp_lift", "reward=task", "num_envs=64", "task.randomize.arm_noise=0",
                    "task.randomize.arm_noise_range=0.1"])
    q = env.robot_qpos[:, : env.n_arm_joints]
    home = env.home_qpos[env.robot_qadr[: env.n_arm_joints]]
    assert (q >= home + env.arm_noise_low * 0.1 - 1e-5).all() and (q <= home + env.arm_noise_high * 0.1 + 1e-5).all()
    spread = (q - home).abs().amax(0)
    assert (spread > 0.5 * 0.1 * (env.arm_noise_high - env.arm_noise_low).abs() / 2).all()   # every joint moves
    assert torch.allclose(env.arm_target, q[:, : env.n_arm], atol=1e-5)   # the servo targets start there too
