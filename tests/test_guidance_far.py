"""Lead-ins (predictor/lead_in.py) and the guidance benchmark from far starts (predictor/guidance_far.py)
on the session's small synthetic human_motion artifact."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from predictor.data import load_motion
from predictor.guidance_far import KINDS, far_guidance_eval, far_guidance_gate, histories, scenes
from predictor.lead_in import add_lead_ins, grasp_frame
from predictor.model import ModelConfig, Predictor
from trackrl_core.stage import compose, to_dict

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def motion(human_motion_artifact):
    return load_motion(human_motion_artifact)


@pytest.fixture(scope="module")
def pcfg():
    return to_dict(compose("predictor_train"))["predictor"]


def test_lead_ins_start_far_pause_and_join_their_clip(motion, pcfg):
    cfg = {**pcfg["train"]["lead_in"], "copies": 3, "retreat_fraction": 0.5}
    train = motion.sequences(0)
    out, seqs = add_lead_ins(motion, train, cfg)
    n_old = len(motion.seq_goal)
    assert len(out.seq_goal) == n_old + 3 * len(train) and len(seqs) == 4 * len(train)
    assert torch.equal(out.sequences(1), motion.sequences(1))            # the validation split is untouched
    assert torch.equal(out.fingertips[: len(motion.fingertips)], motion.fingertips)
    dist, paused = [], []
    for i, s in enumerate(range(n_old, len(out.seq_goal))):
        src = int(train[i // 3])
        a, b = int(out.seq_start[s]), int(out.seq_start[s + 1])
        f, op = out.fingertips[a:b], out.object_pos[a:b]
        clip = motion.fingertips[int(motion.seq_start[src]):int(motion.seq_start[src + 1])]
        # it ends with the clip's own frames (the join frame j0 and after), objects as recorded there
        j0 = next(j for j in range(len(clip)) if len(clip) - j < len(f) and torch.allclose(f[j - len(clip):], clip[j:]))
        tail = len(clip) - j0 - 1                                          # clip frames after the join
        centre = op[0, int(out.seq_target[s])]
        dist.append(float((f[0].mean(0) - centre).norm()))
        paused.append(next(j for j in range(len(f)) if not torch.equal(f[j], f[0])) - 1)   # still frames after the first
        step = (f[1:] - f[:-1]).norm(dim=-1).max()
        assert float(step) < 0.1     # no jump to the clip (starts are >= 10 cm out; the clips reach 50 mm/step)
        k = b - a - tail                                                   # the objects rest during the lead-in
        assert torch.allclose(op[:k], op[:1].expand(k, -1, -1))
        assert float(f[0, :, 2].min()) >= 0.02 - 1e-6                      # it starts above the table
        assert bool((f[:k, :, 2] >= torch.clamp(f[k - 1, :, 2], max=0.02) - 1e-6).all())   # and stays there
        assert int(out.seq_goal[s]) == int(motion.seq_goal[src])
        # labels: never "more of the same" on a still or retreating frame, the way to the join instead
        lab, join = out.next_fingertips[a:b], f[k - 1]
        for t in range(k - 1):
            to_join = (join - f[t]).mean(0)
            if float(to_join.norm()) > 1e-3:
                step = (lab[t] - f[t]).mean(0)
                assert float((step @ to_join) / (step.norm() * to_join.norm())) > 0.99
        assert torch.allclose(lab[k - 1:b - a - 1], f[k:])                  # on the clip: the next frame
    lo, hi = cfg["distance_m"]
    assert lo - 0.05 <= min(dist) and max(dist) <= hi + 0.05 and np.std(dist) > 0.05
    p_lo, p_hi = cfg["pause_steps"]
    assert p_lo <= min(paused) and max(paused) <= p_hi and np.std(paused) > 3   # pauses of many lengths


def test_grasp_frame_is_before_the_goal_object_rises(motion):
    for s in motion.sequences(0).tolist()[:5]:
        a = int(motion.seq_start[s])
        j = grasp_frame(motion, s, 10.0)
        z = motion.object_pos[a:a + j + 1, int(motion.seq_target[s]), 2]
        assert float(z[:-1].max() - z[0]) <= 0.010 + 1e-6


def test_far_histories_start_at_the_distance_above_the_table(motion, pcfg):
    g = pcfg["eval"]["guidance_far"]
    clouds, mask, label, goal, hand = scenes(motion, motion.sequences(1), 16)
    gen = torch.Generator().manual_seed(0)
    for kind in KINDS:
        h = histories(kind, hand, goal, 0.3, 8, {**g, "fps": 20.0}, gen)
        assert h.shape == (16, 8, 5, 3)
        d = torch.cdist(h[:, -1], goal).min(dim=-1).values.min(dim=-1).values
        assert torch.allclose(d, torch.full_like(d, 0.3), atol=1e-4)       # closest fingertip to the surface
        assert float(h[..., 2].min()) >= 0.02 - 1e-6
        moved = (h[:, -1] - h[:, 0]).norm(dim=-1).mean()
        assert (float(moved) > 0.01) == (kind == "away")                   # 7 steps at 5 cm/s = 17.5 mm
        if kind == "robot":
            assert torch.allclose(h[0, -1] - h[0, -1].mean(0), torch.tensor(g["robot_shape"]), atol=1e-4)


def test_a_still_predictor_reaches_nothing_and_misses_the_goal(motion, pcfg):
    # an untrained delta model predicts "stay where you are": no reach from any far start
    model = Predictor(ModelConfig(context=4, layers=1, heads=2, hidden=16, pointnet=[8])).eval()
    g = {**pcfg["eval"]["guidance_far"], "rollouts": 8, "steps": 5}
    out = far_guidance_eval(model, motion, motion.sequences(1), g)
    assert set(out["table"]) == set(KINDS) | {"no_objects", "no_label"}
    for kind in KINDS:
        for d, c in out["table"][kind].items():
            assert c["reach"] == 0.0 and c["step_mm"] < 1e-3 and c["end_mm"] == pytest.approx(1000 * float(d), abs=0.5)
    assert len(far_guidance_gate(out)) == 3 * len(g["distances_m"])


def test_robot_shape_is_the_allegro_home_fingertip_map(pcfg):
    from envs.env import make_env

    env = make_env(["num_envs=1", "device=cpu", "reward=dense", "robot=allegro", "task.randomize.arm_noise=0.0"])
    k = env.keypoints[0]
    shape = torch.tensor(pcfg["eval"]["guidance_far"]["robot_shape"])
    assert torch.allclose(k - k.mean(0), shape, atol=5e-4)
