"""Π_h's command and r_track inside the real TrackEnv (mujoco-warp, CPU), built by the stage-3
assembly, and predictor artifacts that do not fit the task/robot."""

from __future__ import annotations

import pytest
import torch

from envs.commands import PredictedKeypoints
from runners.stage3 import build_env, pi_h_of, predictor_of
from trackrl_core.artifacts import Artifact, ArtifactWriter
from trackrl_core.errors import ArtifactError
from predictor import SCHEMA_VERSION, STAGE, IncrementalPredictor, load_predictor, predictor_artifact
from trackrl_core.stage import compose, to_dict

from test_run import SMALL_PREDICTOR, SMALL_RUN  # tests/ is on sys.path (pytest rootdir mode)

torch.set_num_threads(1)
N, EPISODE = 4, 5


@pytest.fixture(scope="module")
def predictor(human_motion_overrides) -> Artifact:
    return predictor_artifact(compose("predictor_train", human_motion_overrides + SMALL_PREDICTOR +
                                      ["progress=false", "device=cpu"]))


def _rewrite(art: Artifact, path, **model_changes):
    blob = art.torch("model.pt")
    cfg = {**blob["model_config"], **{k: v for k, v in model_changes.items() if k != "state"}}
    state = model_changes.get("state", blob["state_dict"])
    if "vocab" in model_changes:
        state = dict(state, **{"label_embed.weight": torch.zeros(cfg["vocab"], cfg["hidden"])})
    with ArtifactWriter(path, stage=STAGE, schema_version=SCHEMA_VERSION, config={}) as w:
        w.attach_torch("model.pt", {"model_config": cfg, "state_dict": state})
    return path


def test_r_track_in_the_real_env_matches_a_reference_decoder(predictor):
    c = to_dict(compose("run", ["reward=ours", f"num_envs={N}", f"episode_length={EPISODE}"]))
    c["reward"]["commands"]["pi_h"]["artifact"] = str(predictor.path)
    env = build_env(c, "cpu", predictor_of(c))
    i = env.rewards.names.index("track")
    term, weight = pi_h_of(env), env.rewards.weights[i]
    assert isinstance(term, PredictedKeypoints) and "track" not in dict(env.rewards.stateful)   # r_track keeps nothing
    # reference: a second decoder fed by hand with the state before each step, restarted at resets
    ref = IncrementalPredictor(load_predictor(predictor.path), N, "cpu")
    reset_ids = []
    env.on_reset(lambda ids: reset_ids.append(ids.clone()))
    prev = (env.keypoints.clone(), env.object_clouds.clone(), env.object_mask.clone(), env.goal_label.clone())
    gen = torch.Generator().manual_seed(0)
    checked = 0
    with torch.inference_mode():
        for step in range(2 * EPISODE + 2):
            reset_ids.clear()
            kp_before = env.keypoints.clone()
            pred = ref.step(*prev)
            _, _, dones, extras = env.step(torch.rand(N, env.num_actions, generator=gen) * 2 - 1)
            stayed = ~dones                      # worlds whose env.keypoints are still k_{t+1}
            r = env.rewards.last_values[i]
            expected = -weight * env.rewards.scale * ((pred - env.keypoints)[:, env.keypoint_rewarded] ** 2).sum((1, 2))
            torch.testing.assert_close(r[stayed], expected[stayed], atol=1e-6, rtol=1e-4)
            torch.testing.assert_close(term.prediction[stayed], pred[stayed], atol=1e-5, rtol=1e-4)
            checked += int(stayed.sum())
            assert (dones.any()) == (step % EPISODE == EPISODE - 1)   # all worlds time out together
            for ids in reset_ids:
                ref.reset(ids)
            prev = (env.keypoints.clone(), env.object_clouds.clone(), env.object_mask.clone(), env.goal_label.clone())
            assert not torch.equal(env.keypoints, kp_before)
    assert checked >= N * 2 * (EPISODE - 1)
    assert extras["log"]["/track/pred_err_mm"] > 0


def test_predictor_for_another_vocabulary_or_keypoint_layout_is_refused(predictor, human_motion_overrides, tmp_path):
    from runners.train import train

    over = human_motion_overrides + SMALL_PREDICTOR + SMALL_RUN + ["agent.max_iterations=1"]
    vocab10 = _rewrite(predictor, tmp_path / "vocab10.mcap", vocab=10)
    with pytest.raises(ArtifactError, match="vocabulary"):
        train(compose("run", over + [f"reward.commands.pi_h.artifact={vocab10}"]), run_dir=tmp_path / "a")
    state = dict(predictor.torch("model.pt")["state_dict"])
    h = state["head.weight"].shape[1]
    state["head.weight"], state["head.bias"] = torch.zeros(9, h), torch.zeros(9)   # 3 keypoints, not 5
    three = _rewrite(predictor, tmp_path / "three.mcap", state=state)
    with pytest.raises(ArtifactError, match="does not match"):
        train(compose("run", over + [f"reward.commands.pi_h.artifact={three}"]), run_dir=tmp_path / "b")
