"""Retargeting stage (runners/retarget.py): fingertip error per robot on the synthetic human motion,
joint limits, SVH couplings, caching, bad input.

Bound: mean fingertip error < 25 mm with 400 Adam steps (the default 1000 reach 6.6 / 11.4 / 13.5 mm
for allegro / xhand / svh on this data set on the 2-core box); the rest of the error is hand size.
"""

from __future__ import annotations

import numpy as np
import pytest

from trackrl_core.errors import DataError
from runners.retarget import DEMOS, JointMap, joint_limits, retarget_motion, retargeted_artifact, summary
from trackrl_core.stage import compose, to_dict

IK_FAST = ["ik.iterations=400"]
BOUND_MM = 25.0


@pytest.fixture(scope="module")
def retargeted(human_motion_overrides, human_motion_artifact):
    return {r: retargeted_artifact(compose("retarget", human_motion_overrides + IK_FAST + [f"robot={r}"]))
            for r in ("allegro", "xhand", "svh")}


@pytest.mark.parametrize("robot", ["allegro", "xhand", "svh"])
def test_fingertip_error_below_bound(retargeted, human_motion_artifact, robot):
    from envs.robots import load_robot

    art = retargeted[robot]
    s = summary(art)
    print(f"{robot}: {s['error_mm']}")
    assert s["robot"] == robot and s["error_mm"]["mean"] < BOUND_MM
    demos = art.arrays(DEMOS)
    human = human_motion_artifact.arrays("motion.npz")
    assert demos["qpos"].shape[0] == human["fingertips"].shape[0]
    # the reported error is the distance of the MuJoCo keypoints to the human fingertips
    err = np.linalg.norm(demos["fingertips"] - human["fingertips"], axis=-1).mean(-1) * 1000
    assert np.allclose(err, demos["error_mm"], atol=1e-3)
    # far better than leaving the robot at home
    rb = load_robot(to_dict(compose("retarget", [f"robot={robot}"]))["robot"])
    lo, hi = joint_limits(rb)
    assert np.all(demos["qpos"] >= lo - 1e-5) and np.all(demos["qpos"] <= hi + 1e-5)
    # fresh digest: another test may legitimately rewrite the shared file (same data) during the session
    assert art.meta.upstream == {"human_motion": human_motion_artifact.digest}


def test_svh_followers_follow_their_leaders(retargeted):
    from envs.robots import load_robot

    rb = load_robot(to_dict(compose("retarget", ["robot=svh"]))["robot"])
    names = rb.arm_joints + rb.hand_joints
    q = retargeted["svh"].arrays(DEMOS)["qpos"]
    lo, hi = joint_limits(rb)
    for follower, leader, k in rb.couplings:
        f, ld = names.index(follower), names.index(leader)
        assert np.allclose(q[:, f], np.clip(k * q[:, ld], lo[f], hi[f]), atol=1e-5)


def test_cached_by_robot_and_config(retargeted, human_motion_overrides):
    again = retargeted_artifact(compose("retarget", human_motion_overrides + IK_FAST + ["robot=allegro"]))
    assert again.path == retargeted["allegro"].path
    assert len({a.path for a in retargeted.values()}) == 3


def test_retargeted_mcap_passes_the_structural_check(retargeted):
    from trackrl.mcap_check import check_mcap

    report = check_mcap(retargeted["allegro"].path)     # schemas, wall-clock increasing log times
    assert report["stage"] == "retargeted" and report["channels"]["/summary"] == 1


def test_joint_map_limits_and_round_trip():
    import torch
    from envs.robots import load_robot

    rb = load_robot(to_dict(compose("retarget", ["robot=allegro"]))["robot"])
    jm = JointMap(rb, "cpu")
    q = jm.to_q(torch.randn(7, len(jm.free)) * 20)             # any z -> inside the limits
    assert torch.all(q >= jm.full_lo - 1e-6) and torch.all(q <= jm.full_hi + 1e-6)
    mid = (jm.lo + jm.hi) / 2
    assert torch.allclose(jm.to_q(jm.to_z(mid[None]))[0, jm.free], mid, atol=1e-4)


def test_no_sequences_is_a_data_error():
    from envs.robots import load_robot

    rb = load_robot(to_dict(compose("retarget", ["robot=allegro"]))["robot"])
    empty = {"fingertips": np.zeros((0, 5, 3)), "wrist": np.zeros((0, 3)), "seq_start": np.zeros(1, np.int64)}
    with pytest.raises(DataError, match="no sequences"):
        retarget_motion(rb, empty, {}, 20.0)
