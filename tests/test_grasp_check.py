"""Every hand can pick up the task objects, in the env's own physics (envs/grasp_check.py), and the
env's physics parameters are the ones conf/sim/default.yaml states (one place).

The grasp runs are a representative subset of benchmarks/grasp_check.py's table (there: every hand x
object x corner): the heaviest object (potted meat can, 0.44 kg at mass x 1.2) with the Allegro, the
widest (pudding box) with the XHand, the tallest (tomato soup can, which the coupled SVH could not
hold before its chain-torque fix) with the SVH, all in the heavy-and-slippery corner, and the
lightest (foam brick, 22 g: easy to push away while closing) in the light-and-grippy corner.
"""

from __future__ import annotations

import pytest
import torch

from envs import grasp_check, physics
from envs.env import make_env
from trackrl_core.errors import ConfigError
from trackrl_core.objects import OBJECT_MASS
from trackrl_core.stage import compose, to_dict

torch.set_num_threads(1)
pytestmark = pytest.mark.filterwarnings("ignore:Attaching a spec with an empty prefix")

SUBSET = [("allegro", "010_potted_meat_can", "heavy_slippery"),
          ("xhand", "008_pudding_box", "heavy_slippery"),
          ("svh", "005_tomato_soup_can", "heavy_slippery"),
          ("svh", "061_foam_brick", "light_grippy")]


@pytest.mark.parametrize("robot,obj,corner", SUBSET, ids=[f"{r}-{o}-{c}" for r, o, c in SUBSET])
def test_hand_lifts_and_holds_task_object(robot, obj, corner):
    r = grasp_check.check(robot, obj, corner)
    assert r.lifted, f"{robot} x {obj} ({corner}): the COM rose only {r.lift:.3f} m"
    assert r.held, f"{robot} x {obj} ({corner}): the COM fell to {r.hold_min:.3f} m during the hold"
    assert r.slip < 0.02, f"{robot} x {obj} ({corner}): slipped {1000 * r.slip:.1f} mm in the hand"
    assert r.coupling_error < 0.02, f"{robot}: a follower left k*leader by {r.coupling_error:.3f} rad"
    # the world ran the corner of the task's randomisation ranges
    dr = to_dict(compose("env"))["task"]["randomize"]
    heavy = corner == "heavy_slippery"
    assert r.mass == pytest.approx(OBJECT_MASS[obj] * dr["mass_scale"][1 if heavy else 0], rel=1e-5)
    assert r.friction == pytest.approx(physics.DEFAULT.contact["object"].friction[0]
                                       * dr["friction_scale"][0 if heavy else 1], rel=1e-5)


def test_env_builds_with_its_sim_config():
    """The env's model carries conf/sim/default.yaml's values; a sim override reaches every geom."""
    env = make_env(["num_envs=1", "reward=task", "task.objects=[061_foam_brick]"])
    m, p = env.mj_model, physics.DEFAULT
    assert env.physics == p
    assert m.opt.timestep == pytest.approx(p.dt) and env.decimation == p.decimation
    obj = m.geom("object_0_geom").id
    assert tuple(m.geom_friction[obj]) == pytest.approx(p.contact["object"].friction)
    assert m.geom_priority[obj] == p.contact["object"].priority
    assert tuple(m.geom_solref[obj]) == pytest.approx(p.solref)
    env = make_env(["num_envs=1", "reward=task", "task.objects=[061_foam_brick]",
                    "sim.contact.object.friction=[0.5,0.01,0.001]", "sim.contact.hand.condim=6"])
    m = env.mj_model
    assert tuple(m.geom_friction[m.geom("object_0_geom").id]) == pytest.approx((0.5, 0.01, 0.001))
    assert m.geom_condim[m.geom("palm_geom").id] == 6
    assert physics.active() == physics.DEFAULT  # the override stayed inside that env's build


def test_bad_sim_config_is_one_clear_error():
    with pytest.raises(ConfigError, match=r"sim.solver='gauss_seidel' is not one of"):
        make_env(["num_envs=1", "reward=task", "sim.solver=gauss_seidel"])
    with pytest.raises(ConfigError, match=r"sim.contact.object: friction needs 3 numbers"):
        make_env(["num_envs=1", "reward=task", "sim.contact.object.friction=[1.0]"])
