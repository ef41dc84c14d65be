"""Robot specs without the simulator: registry sweep, names, keypoint maps, FK, actions, bad input."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

from envs import physics
from envs.robots import known_robots, load_robot
from envs.robots.kinematics import KeypointKinematics, mujoco_site_positions
from envs.robots.registry import robot_config
from envs.robots.spec import HUMAN_ORDER
from tests.test_robot_module import ROBOT as TEST_ROBOT
from trackrl_core.errors import ConfigError
from trackrl_core.stage import compose, to_dict

torch.set_num_threads(1)
# MuJoCo warns at compile that an empty attach prefix may not save to XML; our names are unique.
pytestmark = pytest.mark.filterwarnings("ignore:Attaching a spec with an empty prefix")
DOCS = Path(__file__).resolve().parents[1] / "docs" / "robots"
BUILT_IN = [n for n in known_robots() if n != "custom"]
VARIANTS = {"allegro": [], "xhand": [], "svh": [], "svh_uncoupled": ["coupled=false"]}
# (actions, hand joints): Allegro 16, XHand 12, SVH 9 driven of 20 (all 20 uncoupled); arm 7.
EXPECTED = {"allegro": (23, 16), "xhand": (19, 12), "svh": (16, 20), "svh_uncoupled": (27, 20)}


@pytest.fixture(scope="module")
def robots():
    return {v: load_robot(robot_config(v.split("_")[0], o)) for v, o in VARIANTS.items()}


def test_registry_sweep_every_robot_builds_steps_and_is_pictured():
    """Every built-in robot and the test-only one (from outside the package: no picture needed)."""
    assert {"allegro", "xhand", "svh", "custom"} <= set(known_robots())
    outside = to_dict(compose("env", TEST_ROBOT))["robot"]
    for cfg in [robot_config(name) for name in BUILT_IN] + [outside]:
        robot = load_robot(cfg)
        model = robot.model
        data = mujoco.MjData(model)
        data.ctrl[:] = robot.home_ctrl()
        for _ in range(5):
            mujoco.mj_step(model, data)
        assert np.isfinite(data.qpos).all()
        assert [k.human for k in robot.keypoints] == list(HUMAN_ORDER)
        assert all(model.site(s).id >= 0 for s in robot.keypoint_sites)
        assert robot.num_actions == model.nu
        if robot.module.startswith("envs.robots."):   # a committed robot keeps its picture
            assert (DOCS / f"{robot.name}.png").is_file(), f"no picture docs/robots/{robot.name}.png"


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_dofs_and_home_pose(robots, variant):
    robot = robots[variant]
    actions, hand_joints = EXPECTED[variant]
    assert robot.num_actions == actions and len(robot.hand_joints) == hand_joints
    assert len(robot.arm_joints) == len(robot.arm_actuators) == 7
    model = robot.model
    data = mujoco.MjData(model)
    for joint, value in robot.home_qpos.items():
        data.qpos[model.joint(joint).qposadr[0]] = value
    mujoco.mj_kinematics(model, data)
    palm = model.body(robot.palm_body).id
    assert 0.2 <= data.xpos[palm][2] <= 0.3 and np.linalg.norm(data.xpos[palm][:2]) < 0.05
    # Palm faces down: the hand's -x (palm normal) points along world -z.
    assert data.xmat[palm].reshape(3, 3)[:, 0] @ [0, 0, 1] > 0.99
    hand_mass = model.body_subtreemass[model.body("hand_mount").id]
    assert 0.7 < hand_mass < 1.5


def test_allegro_keypoint_map_fills_little_with_ring(robots):
    robot = robots["allegro"]
    slots = {k.human: k for k in robot.keypoints}
    assert slots["little"].sites == ["rf_tip"] and slots["little"].rewarded
    assert sorted(slots["ring"].sites) == ["mf_tip", "rf_tip"] and not slots["ring"].rewarded
    w = robot.keypoint_matrix()
    assert np.allclose(w.sum(1), 1.0) and w[3].max() == pytest.approx(0.5)
    for name in ("xhand", "svh"):
        assert all(len(k.sites) == 1 and k.rewarded for k in robots[name].keypoints)


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_fk_matches_mujoco_sites(robots, variant):
    robot = robots[variant]
    fk = KeypointKinematics(robot)  # float32, as the env uses it
    model = robot.model
    rng = np.random.default_rng(0)
    rngs = np.array([model.joint(j).range for j in fk.joint_names])
    q = rng.uniform(rngs[:, 0], rngs[:, 1], size=(256, len(rngs)))
    ours = fk.site_positions(torch.tensor(q, dtype=torch.float32)).numpy()
    ref = mujoco_site_positions(robot, q)
    assert np.abs(ours - ref).max() < 1e-5
    slots = fk.keypoints(torch.tensor(q[:4], dtype=torch.float32)).numpy()
    assert slots.shape == (4, 5, 3)
    assert np.allclose(slots, np.einsum("ks,bsd->bkd", robot.keypoint_matrix(), ref[:4]), atol=1e-5)


def test_action_to_ctrl_semantics(robots):
    robot = robots["xhand"]
    lo, hi = robot.ctrl_range[:, 0], robot.ctrl_range[:, 1]
    na = len(robot.arm_actuators)
    arm_target = torch.tensor(robot.home_ctrl()[:na], dtype=torch.float32).repeat(3, 1)
    a = torch.zeros(3, robot.num_actions)
    a[0], a[1] = -1.0, 1.0
    a[2, :na] = 0.5
    ctrl = robot.action_to_ctrl(a, arm_target, dt=physics.CONTROL_DT).numpy()
    assert np.allclose(ctrl[0, na:], lo[na:], atol=1e-6) and np.allclose(ctrl[1, na:], hi[na:], atol=1e-6)
    assert np.allclose(ctrl[2, na:], 0.5 * (lo[na:] + hi[na:]), atol=1e-6)
    step = robot.arm_speed * physics.CONTROL_DT * 0.5
    assert np.allclose(ctrl[2, :na], np.clip(arm_target[2].numpy() + step, lo[:na], hi[:na]), atol=1e-6)
    far = robot.action_to_ctrl(torch.ones(1, robot.num_actions), torch.tensor(hi[None, :na] - 1e-3,
                                                                              dtype=torch.float32))
    assert np.allclose(far[0, :na].numpy(), hi[:na], atol=1e-5)  # clamped to the joint range


def test_attach_to_scene_keeps_or_prefixes_names(robots):
    robot = robots["svh"]
    for prefix in ("", "r0/"):
        scene = mujoco.MjSpec()
        physics.apply_options(scene)
        physics.add_table(scene)
        robot.attach_to(scene, prefix=prefix)
        model = scene.compile()
        assert model.nu == robot.num_actions and model.neq == len(robot.couplings) == 11
        for name in robot.actuators:
            assert model.actuator(prefix + name).id >= 0
        for name in robot.keypoint_sites + robot.arm_joints:
            assert model.site(prefix + name).id >= 0 if name.endswith("_tip") else model.joint(prefix + name).id >= 0
        assert model.opt.timestep == pytest.approx(physics.TIMESTEP)


def test_custom_robot_from_mjcf_file(robots, tmp_path):
    allegro = robots["allegro"]
    path = tmp_path / "allegro.xml"
    path.write_text(allegro.build().to_xml())
    cfg = robot_config("custom", [f"mjcf={path}"])
    cfg["keypoints"] = robot_config("allegro")["keypoints"]
    cfg["home_qpos"] = allegro.home_qpos
    custom = load_robot(cfg)
    assert custom.arm_actuators == allegro.arm_actuators and custom.hand_actuators == allegro.hand_actuators
    q = np.array([[allegro.home_qpos[j] for j in allegro.arm_joints + allegro.hand_joints]])
    assert np.abs(mujoco_site_positions(custom, q) - mujoco_site_positions(allegro, q)).max() < 1e-9
    assert custom.base_pos == pytest.approx(allegro.base_pos)


# ------------------------------------------------------------------------------- bad input
def test_unknown_robot_lists_known_ones():
    with pytest.raises(ConfigError, match=r"'shadow'.*allegro.*svh.*xhand"):
        load_robot({"name": "shadow"})


def test_a_config_saved_before_robot_yamls_named_their_module_loads_the_built_in():
    cfg = robot_config("svh")
    del cfg["module"]                     # as in a kept model's .hydra/config.yaml (models/)
    assert load_robot(cfg).module == "envs.robots.svh" and load_robot(cfg).num_actions == 16


def test_keypoint_naming_missing_site():
    cfg = robot_config("xhand")
    cfg["keypoints"][2]["sites"] = ["middle_fingertip_nope"]
    with pytest.raises(ConfigError, match=r"site\(s\) \['middle_fingertip_nope'\].*do not exist"):
        load_robot(cfg)


def test_keypoints_out_of_order():
    cfg = robot_config("xhand")
    cfg["keypoints"] = cfg["keypoints"][::-1]
    with pytest.raises(ConfigError, match="in order"):
        load_robot(cfg)


def test_mjcf_missing_or_broken(tmp_path):
    def custom(*overrides):
        cfg = robot_config("custom", overrides)
        cfg["keypoints"] = robot_config("allegro")["keypoints"]
        return cfg

    with pytest.raises(ConfigError, match="no such file"):
        load_robot(custom(f"mjcf={tmp_path / 'absent.xml'}"))
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body name='arm_base'><geom type='nonsense'/></body>"
                      "</worldbody></mujoco>")
    with pytest.raises(ConfigError, match="broken.xml"):
        load_robot(custom(f"mjcf={broken}"))
    with pytest.raises(ConfigError, match="robot.mjcf: required") as e:   # both missing: both named
        load_robot(robot_config("custom"))
    assert "robot.keypoints=[]: expected a list (5 of them)" in str(e.value)


def test_actuator_count_must_match_action_spec(robots):
    allegro = robots["allegro"]
    short = dataclasses.replace(allegro, hand_actuators=allegro.hand_actuators[:-1])
    with pytest.raises(ConfigError, match="23 actuators but the action spec has 22"):
        short.validate()


def test_hydra_overrides_reach_the_robot(tmp_path):
    """`robot=svh robot.coupled=false` and `robot=custom robot.mjcf=...` through Hydra's composition."""
    from trackrl_core.stage import CONF_DIR

    if not (CONF_DIR / "env.yaml").is_file():
        pytest.skip("conf/env.yaml (the env stage config) is not there to compose")
    cfg = to_dict(compose("env", ["robot=svh", "robot.coupled=false"]).robot)
    assert load_robot(cfg).num_actions == 27
    path = tmp_path / "svh.xml"
    path.write_text(load_robot(robot_config("svh")).build().to_xml())
    keypoints = "[" + ",".join(f"{{human:{h},sites:[{s}]}}" for h, s in zip(
        HUMAN_ORDER, ["thumb_tip", "index_tip", "middle_tip", "ring_tip", "pinky_tip"])) + "]"
    cfg = to_dict(compose("env", ["robot=custom", f"robot.mjcf={path}", f"robot.keypoints={keypoints}"]).robot)
    custom = load_robot(cfg)
    assert custom.num_actions == 16 and custom.model.neq == 11
