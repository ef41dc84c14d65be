"""benchmarks/e2e_speed.py on CPU at a tiny size: the breakdown adds up, and the speed options do not
change what PPO learns (same seed: the same losses and returns as the per-step-sync baseline with the
speed defaults before issue 31, the ring Π_h decoder included; the pool-first PointNet and the fused
decoder give the same losses)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
import torch

from predictor import predictor_artifact
from trackrl_core.stage import compose

from test_run import SMALL_PREDICTOR  # tests/ is on sys.path (pytest rootdir mode)

torch.set_num_threads(1)
SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "e2e_speed.py"


@pytest.fixture(scope="module")
def e2e_speed():
    spec = importlib.util.spec_from_file_location("e2e_speed", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_breakdown_shares_add_up_and_speed_options_keep_the_losses(e2e_speed, human_motion_overrides, tmp_path):
    art = predictor_artifact(compose("predictor_train", human_motion_overrides + SMALL_PREDICTOR +
                                     ["progress=false", "device=cpu"]))
    out = tmp_path / "e2e.json"
    results = e2e_speed.main(["--device", "cpu", "--num-envs", "8", "--iterations", "1", "--warmup", "0",
                              "--predictor", str(art.path), "--variants", "before+baseline,graph+prefetch+poolfirst",
                              "--out", str(out), *human_motion_overrides, "episode_length=5",
                              "agent.num_steps_per_env=4", "agent.algorithm.num_learning_epochs=1",
                              "agent.actor.hidden_dims=[32,32]", "agent.critic.hidden_dims=[32,32]"])
    assert [r["variant"] for r in results] == ["before+baseline", "graph+prefetch+poolfirst"]
    for r in results:
        assert "error" not in r, r.get("error")
        assert set(r["share"]) == set(e2e_speed.PARTS)
        assert sum(r["share"].values()) == pytest.approx(1.0, abs=1e-9)
        assert all(v > 0 for v in r["ms_per_iteration"].values()), r["ms_per_iteration"]
        assert r["agent_steps_per_s"] > 0 and r["num_envs"] == 8 and not r["pi_h_graphed"]  # CPU: eager
    base, fast = results
    assert fast["update"]["pool_first"] and not base["update"]["pool_first"]   # the variant reached the model
    # the decoder before issue 31 and today's: the same function (float32 on CPU: the same losses)
    assert (base["pi_h_decoder"], fast["pi_h_decoder"]) == ("IncrementalPredictor", "FusedDecoder")
    assert len(base["losses"]) == 2 and base["losses"] == fast["losses"]
    assert base["mean_returns"] == fast["mean_returns"] and base["mean_returns"][-1] is not None
    assert json.loads(out.read_text())["results"][1]["share"] == fast["share"]
    # the benchmark's CUDA-graph check runs the eager fallback on CPU: identical outputs
    for decoder in ("ring", "fused"):
        check = e2e_speed.check_pi_h_graph(str(art.path), 8, 1, "cpu", {"pi_h_decoder": decoder})
        assert check["float32"] == {"max_abs_diff_m": 0.0, "graphed": False} and not check["bfloat16"]["graphed"]
