"""Π_h's guidance evaluation (predictor/guidance.py): scores on hand-made trajectories, the
robot-like perturbations, the baselines, and a run on a trained tiny predictor."""

from __future__ import annotations

import math

import pytest
import torch

from predictor.guidance import extrapolate, format_guidance, guidance_eval, perturb, score

torch.set_num_threads(1)
J, T_G, LIFT = 16, 10, 5


def _sphere(n=200, r=0.03):
    g = torch.Generator().manual_seed(0)
    p = torch.randn(n, 3, generator=g)
    return r * p / p.norm(dim=-1, keepdim=True)


def _scene():
    """A human hand closing from 20 cm onto a 3 cm-radius ball at the origin by frame T_G, then
    lifting with it by 5 cm over LIFT frames."""
    t = torch.arange(J, dtype=torch.float32)
    approach = (1 - (t / T_G).clamp(max=1.0))[:, None]                      # 1 -> 0 at T_G
    start, grasp = torch.tensor([0.2, 0.0, 0.1]), torch.tensor([0.04, 0.0, 0.0])
    centre = grasp + approach * (start - grasp)                              # [J, 3]
    lift = 0.05 * ((t - T_G) / LIFT).clamp(0, 1)[:, None] * torch.tensor([0.0, 0.0, 1.0])
    spread = torch.linspace(-0.02, 0.02, 5)[:, None] * torch.tensor([0.0, 1.0, 0.0])
    human = (centre + lift)[:, None] + spread[None]                          # [J, 5, 3]
    return human[None], _sphere()[None], torch.tensor([T_G]), torch.tensor([0.05])


def test_a_rollout_that_closes_on_the_object_scores_better_than_one_that_drifts_past():
    human, cloud, t_g, rise = _scene()
    closing = human.clone()
    closing[:, :T_G + 1] += torch.tensor([0.0, 0.0, 0.008])                  # 8 mm above the human's path
    past = human.clone()
    past[:, 1:, :, 0] -= torch.linspace(0, 0.3, J - 1)[None, :, None]         # overshoots through the object
    past[:, T_G:, :, 2] = past[:, T_G:T_G + 1, :, 2]                           # and never rises
    a = score(closing, human, cloud, t_g, rise, LIFT, reach_mm=30.0, rise_mm=20.0)
    b = score(past, human, cloud, t_g, rise, LIFT, reach_mm=30.0, rise_mm=20.0)
    assert a["surf_mm"] < 30 < b["surf_mm"] and a["err_mm"] < b["err_mm"]
    assert (a["reach"], b["reach"]) == (1.0, 0.0)
    assert (a["rise"], b["rise"]) == (1.0, 0.0) and a["n_lifted"] == 1
    # an object that did not rise is not scored for "rise"
    assert math.isnan(score(closing, human, cloud, t_g, rise * 0, LIFT, 30.0, 20.0)["rise"])


def test_perturbations_are_robot_like_histories():
    human, *_ = _scene()
    human = human.repeat(8, 1, 1, 1)
    g = torch.Generator().manual_seed(0)
    off = perturb(human, "offset", 0.05, g) - human
    torch.testing.assert_close(off.norm(dim=-1), torch.full(off.shape[:-1], 0.05))
    assert (off[..., 2] >= 0).all() and off.std(dim=(1, 2)).max() < 1e-6    # one constant offset per rollout
    lag = perturb(human, "lag", 0.5, g)
    torch.testing.assert_close(lag[:, ::2][:, :J // 2], human[:, :J // 2])  # frame 2j shows the human at j
    torch.testing.assert_close(perturb(human, "none", 0.0, g), human)
    with pytest.raises(ValueError):
        perturb(human, "teleport", 1.0, g)


def test_baselines_extrapolate_from_the_perturbed_history():
    human, *_ = _scene()
    t0 = torch.tensor([4])
    cv, cp = extrapolate(human, t0, velocity=True), extrapolate(human, t0, velocity=False)
    torch.testing.assert_close(cv[:, :5], human[:, :5])
    torch.testing.assert_close(cv[0, 7], human[0, 4] + 3 * (human[0, 4] - human[0, 3]))
    torch.testing.assert_close(cp[0, 12], human[0, 4])


def test_guidance_of_a_trained_tiny_predictor(human_motion_overrides, human_motion_artifact):
    from predictor import load_predictor, predictor_artifact
    from predictor.data import clouds_at, load_motion
    from predictor.guidance import grasp_frames
    from trackrl_core.stage import compose, to_dict

    from test_run import SMALL_PREDICTOR

    cfg = compose("predictor_train", human_motion_overrides + SMALL_PREDICTOR + ["progress=false", "device=cpu"])
    art = predictor_artifact(cfg)
    stored = next(iter(art.messages("/predictor/metrics")))["eval"]["guidance"]   # stage 2 wrote it
    assert stored["methods"] == ["model", "constant_velocity", "constant_position"]
    data = load_motion(human_motion_artifact)
    val = data.sequences(1)
    gcfg = {**to_dict(cfg)["predictor"]["eval"]["guidance"], "horizons": [2, 4], "hold_steps": 3}
    out = guidance_eval(load_predictor(art), data, val, gcfg)
    assert out["grasped"] >= 1 and set(out["table"]) == {"none", "offset_20mm", "offset_50mm", "lag_0.5"}
    for by_h in out["table"].values():
        for by_m in by_h.values():
            assert set(by_m) == {"model", "constant_velocity", "constant_position"}
            assert all(s["surf_mm"] > 0 and s["n"] >= 1 for s in by_m.values())
    # constant position from an unperturbed history, by hand: the fingertips at t_g - 2, scored at t_g
    t_g = grasp_frames(data, val)
    keep = t_g - 2 >= 1
    surf = []
    for s, tg in zip(val[keep].tolist(), t_g[keep].tolist()):
        a = int(data.seq_start[s])
        cloud = clouds_at(data, torch.tensor([[a + tg]]), data.seq_rows[s:s + 1])[0, 0, int(data.seq_target[s])]
        surf.append(torch.cdist(data.fingertips[a + tg - 2], cloud).min(-1).values.mean())
    assert out["table"]["none"]["2"]["constant_position"]["surf_mm"] == pytest.approx(
        float(torch.stack(surf).mean()) * 1000, rel=1e-4)
    assert set(out["static"]["model"]) <= {"1-10", "11-50", "51-100", "101-300"} and out["static"]["model"]
    assert "guidance on" in format_guidance(out)
