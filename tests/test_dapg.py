"""Retargeting + DAPG baseline (runners/dapg.py): schedule, action convention, demo layouts, the joint
BC+PPO update, bad demo sets. Demos: the session's synthetic human motion retargeted with 300 IK steps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from runners.dapg import DAPGPPO, bc_weight, demo_actions
from trackrl_core.errors import ArtifactError, DataError
from trackrl_core.stage import compose, to_dict

torch.set_num_threads(1)
FAST_IK = ["reward.algorithm.demos.ik.iterations=300"]


def test_dapg_weight_schedule():
    assert bc_weight(0, 1.0, 0.95) == 1.0
    assert bc_weight(10, 1.0, 0.95) == pytest.approx(0.95 ** 10)
    assert bc_weight(3, 1e-2, 0.95) == pytest.approx(1e-2 * 0.95 ** 3)
    w = [bc_weight(k, 1.0, 0.95) for k in range(50)]
    assert all(a > b for a, b in zip(w, w[1:])) and bc_weight(7, 2.0, 1.0) == 2.0


@pytest.mark.parametrize("robot", ["allegro", "svh"])
def test_demo_actions_reproduce_the_next_targets(robot):
    from envs.robots import load_robot

    rb = load_robot(to_dict(compose("run", [f"robot={robot}"]))["robot"])
    rng = np.random.default_rng(0)
    lo, hi = rb.ctrl_range[:, 0], rb.ctrl_range[:, 1]
    ctrl = np.clip(rb.home_ctrl() + rng.normal(0, 0.005, (6, rb.num_actions)), lo, hi)   # arm steps < arm_speed*dt
    dt = 0.05
    act = demo_actions(rb, ctrl, dt)
    assert act.shape == (5, rb.num_actions) and np.all(np.abs(act) <= 1)
    # small arm steps are not clipped: the env's own conversion gives back ctrl_{t+1}
    nxt = rb.action_to_ctrl(torch.as_tensor(act), torch.as_tensor(ctrl[:-1, :len(rb.arm_actuators)]), dt=dt)
    assert np.allclose(nxt.numpy(), ctrl[1:], atol=1e-5)


@pytest.fixture(scope="module")
def env_and_runner(human_motion_overrides, human_motion_artifact, tmp_path_factory):
    """An env with reward=dapg and a TrackrlRunner around it (DAPGPPO built through the runner)."""
    from runners.runner import InstrumentedEnv, TrackrlRunner, train_cfg_from
    from runners.stage3 import agent_config, build_env

    # no observation normaliser: its first update would shift the demos' inputs and mask the BC progress
    c = to_dict(compose("run", human_motion_overrides + ["scale=smoke", "reward=dapg", "agent.actor.obs_normalization=false",
                                                        "agent.algorithm.learning_rate=1e-3"] + FAST_IK))
    env = build_env(c, "cpu")
    agent = agent_config(c)
    agent["algorithm"]["lambda0"] = 100.0
    runner = TrackrlRunner(InstrumentedEnv(env), train_cfg_from(agent, env.num_envs),
                           log_dir=str(tmp_path_factory.mktemp("dapg")), device="cpu")
    return c, env, runner


def test_demo_observations_have_the_env_layouts(env_and_runner):
    c, env, runner = env_and_runner
    alg = runner.alg
    assert isinstance(alg, DAPGPPO) and set(alg.upstream) == {"retargeted"}
    live = env.get_observations()
    for g in ("policy", "cloud"):
        assert alg.demo_obs[g].shape[1] == live[g].shape[1]
    n_q = env.robot_qpos.shape[1]
    policy = alg.demo_obs["policy"]
    assert torch.all(policy[:, 2 * n_q:2 * n_q + env.num_actions].abs() <= 1)        # previous actions
    assert torch.allclose(policy[:, 2 * n_q + env.num_actions + 3:2 * n_q + env.num_actions + 7].norm(dim=-1),
                          torch.ones(len(policy)), atol=1e-4)                         # palm quaternion
    onehot = policy[:, -22:]
    assert torch.all(onehot.sum(-1) == 1) and torch.all(onehot[:, 0] == 0)            # a DexYCB goal label
    assert torch.all(alg.demo_actions.abs() <= 1) and alg.demo_info["pairs"] == len(alg.demo_actions)


def test_zero_grad_hook_adds_exactly_the_weighted_bc_gradient(env_and_runner):
    _, _, runner = env_and_runner
    alg = runner.alg
    params = [p for p in alg.actor.parameters() if p.requires_grad]
    alg._in_update = True      # as during CappedLrPPO.update
    try:
        torch.manual_seed(1)
        alg.optimizer.zero_grad()
    finally:
        alg._in_update = False
    hooked = [p.grad.clone() for p in params]
    alg.optimizer.zero_grad()
    assert all(p.grad is None for p in params)          # inactive outside update(): plain zero_grad
    torch.manual_seed(1)
    (bc_weight(alg.bc_iteration, alg.lambda0, alg.lambda1) * alg.bc_loss()).backward()
    assert all(torch.allclose(a, p.grad) for a, p in zip(hooked, params))
    assert sum(float(g.abs().sum()) for g in hooked) > 0
    alg.optimizer.zero_grad()


def test_joint_update_lowers_the_bc_loss(env_and_runner):
    _, _, runner = env_and_runner
    alg = runner.alg
    torch.manual_seed(0)
    with torch.no_grad():
        before = float(alg.bc_loss(batch_size=10 ** 6))
    runner.learn(3)
    with torch.no_grad():
        after = float(alg.bc_loss(batch_size=10 ** 6))
    rows = runner.curves
    assert [r["loss"]["bc_weight"] for r in rows] == pytest.approx([100.0, 95.0, 90.25])
    assert all(r["loss"]["bc"] > 0 for r in rows) and alg.bc_iteration == 3
    assert after < before - 0.5, (before, after)   # 24.2 -> 22.5 measured; λ0=0: 24.1 -> 24.2


def test_dapg_run_records_the_demos_digest(human_motion_overrides, human_motion_artifact, tmp_path):
    from runners.train import train
    from trackrl_core.artifacts import Artifact

    res = train(compose("run", human_motion_overrides + ["scale=smoke", "reward=dapg_dense"] + FAST_IK),
                run_dir=tmp_path)
    art = Artifact(res.artifact, stage="run", schema_version=1)
    assert set(art.meta.upstream) == {"retargeted"} and art.meta.config["reward"]["method"] == "dapg_dense"
    assert torch.load(tmp_path / "model_1.pt", weights_only=False)["dapg_iteration"] == 2


def test_empty_demo_set_is_a_data_error(env_and_runner):
    _, env, runner = env_and_runner
    alg = runner.alg
    alg.max_error_mm = 0.0
    try:
        with pytest.raises(DataError, match="no demos for robot allegro"):
            alg.attach_demos(env)
    finally:
        alg.max_error_mm = 50.0


def test_demos_of_another_robot_are_refused(env_and_runner, human_motion_overrides):
    from runners.retarget import retargeted_artifact

    _, env, runner = env_and_runner
    other = retargeted_artifact(compose("retarget", human_motion_overrides + ["robot=xhand", "ik.iterations=50"]))
    alg = runner.alg
    alg.demo_cfg = {"artifact": str(other.path)}
    with pytest.raises(ArtifactError, match="retargeted to robot 'xhand'"):
        alg.attach_demos(env)


def test_checkpoint_keeps_the_dapg_iteration(env_and_runner):
    _, _, runner = env_and_runner
    alg = runner.alg
    kept = alg.bc_iteration
    alg.bc_iteration = 7                       # not the 0 a fresh algorithm has: a load that drops it fails
    saved = alg.save()
    alg.bc_iteration = 0
    alg.load(saved, None, True)
    assert alg.bc_iteration == 7 == saved["dapg_iteration"]
    alg.bc_iteration = kept


def test_warm_start_fits_the_demos(env_and_runner):
    _, _, runner = env_and_runner
    alg = runner.alg
    torch.manual_seed(0)
    with torch.no_grad():
        before = float(alg.bc_loss(batch_size=10 ** 6))
    alg.warmstart_epochs, alg.warmstart_lr = 30, 3e-3
    alg.warm_start()
    with torch.no_grad():
        after = float(alg.bc_loss(batch_size=10 ** 6))
    assert after < before - 2.0, (before, after)
