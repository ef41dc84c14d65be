"""Robot physics on mujoco-warp's CPU device: random actions stay sane, the scripted grasp lifts a box,
SVH couplings hold. One compiled warp model per robot variant and timestep (module-scoped), few
worlds. Timesteps: envs.physics.TIMESTEP (conf/sim/default.yaml's 1/120 s, the released code's, what
the env runs) and a finer 1/240 s; control stays at 20 Hz."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from envs import physics
from envs.robots import load_robot, scripted
from envs.robots.registry import robot_config
from envs.robots.warpsim import WarpSim

torch.set_num_threads(1)
pytestmark = pytest.mark.filterwarnings("ignore:Attaching a spec with an empty prefix")
VARIANTS = {"allegro": [], "xhand": [], "svh": [], "svh_uncoupled": ["coupled=false"]}
NWORLD = 4
SECONDS = 5.0
LIMIT_SLACK = 0.05   # rad: joint limits are soft constraints; "far past" means beyond this
CASES = [(v, dt) for dt in (physics.TIMESTEP, 1.0 / 240.0) for v in VARIANTS]
IDS = [f"{v}-dt{round(1 / dt)}" for v, dt in CASES]


def _robot(variant):
    return load_robot(robot_config(variant.split("_")[0], VARIANTS[variant]))


@pytest.fixture(scope="module", params=CASES, ids=IDS)
def random_rollout(request):
    """4 worlds, table + box + robot, uniform random actions at 20 Hz for 5 simulated seconds."""
    variant, dt = request.param
    robot = _robot(variant)
    model = scripted.grasp_scene(robot, timestep=dt).compile()
    qpos0 = scripted.home_qpos0(robot, model)
    act_ids = scripted.actuator_ids(robot, model)
    ctrl = np.zeros((NWORLD, model.nu), np.float32)
    ctrl[:, act_ids] = robot.home_ctrl()
    sim = WarpSim(model, NWORLD, steps_per_call=int(round(physics.CONTROL_DT / dt)), qpos0=qpos0,
                  ctrl0=ctrl[0], nconmax=96, njmax=384)
    gen = torch.Generator().manual_seed(0)
    na = len(robot.arm_actuators)
    arm_target = torch.tensor(ctrl[:, act_ids[:na]])
    jids = [model.joint(j).id for j in robot.arm_joints + robot.hand_joints]
    adr = model.jnt_qposadr[jids]
    lo, hi = model.jnt_range[jids].T
    worst_excess, finite = 0.0, True
    for _ in range(int(SECONDS / physics.CONTROL_DT)):
        action = torch.rand(NWORLD, robot.num_actions, generator=gen) * 2 - 1
        target = robot.action_to_ctrl(action, arm_target)
        arm_target = target[:, :na]
        ctrl[:, act_ids] = target.numpy()
        sim.set_ctrl(ctrl)
        sim.step()
        q = sim.qpos
        finite &= bool(np.isfinite(q).all() and np.isfinite(sim.qvel).all())
        worst_excess = max(worst_excess, float(np.max(np.maximum(q[:, adr] - hi, lo - q[:, adr]))))
    return variant, finite, worst_excess, sim.ncon


def test_random_actions_stay_finite_and_within_limits(random_rollout):
    variant, finite, worst_excess, ncon = random_rollout
    assert finite, f"{variant}: NaN/inf state under random actions"
    assert worst_excess < LIMIT_SLACK, f"{variant}: a joint went {worst_excess:.3f} rad past its limit"


@pytest.fixture(scope="module", params=CASES, ids=IDS)
def grasp(request):
    variant, dt = request.param
    robot = _robot(variant)
    return variant, robot, scripted.run_grasp(robot, nworld=1, timestep=dt)


def test_scripted_grasp_lifts_and_holds_box(grasp):
    variant, robot, res = grasp
    assert res["lift"][0] >= 0.10, f"{variant}: box lifted only {res['lift'][0]:.3f} m"
    assert res["hold_seconds"] >= 2.0
    assert res["hold_min_lift"][0] >= 0.10, (
        f"{variant}: box fell to {res['hold_min_lift'][0]:.3f} m during the {res['hold_seconds']} s hold")


def test_svh_couplings_hold_during_grasp(grasp):
    variant, robot, res = grasp
    if not robot.couplings:
        pytest.skip(f"{variant} has no coupled joints")
    assert len(robot.couplings) == 11
    assert res["coupling_error"] < 0.02, f"follower off k*leader by {res['coupling_error']:.4f} rad"
