"""The best policy kept in the repository (runners/best_model.py): small, played, continued, replaced
only by a better run."""

from __future__ import annotations

import json
import shutil

import pytest
import torch

from runners.best_model import keep_best, score
from runners.play import play
from runners.train import train
from tests.test_run import SMALL_RUN
from trackrl_core.stage import compose

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return train(compose("run", SMALL_RUN + ["reward=dense", "agent.max_iterations=2"]),
                 run_dir=tmp_path_factory.mktemp("run"))


def test_score_orders_success_then_lifting_then_closeness():
    row = lambda s, l, d: {"success_rate": s, "log": {"Metrics/lifted": l, "Metrics/closest_fingertip_m": d}}
    assert score([row(0.1, 0.0, 0.5)]) > score([row(0.0, 0.9, 0.01)]) > score([row(0.0, 0.0, 0.02)])
    assert score([row(0.0, 0.0, 0.02)]) > score([row(0.0, 0.0, 0.2)])


def test_kept_model_is_small_played_and_continued(run, tmp_path):
    models = tmp_path / "models"
    dest, replaced, _ = keep_best(run.run_dir, models)
    assert replaced and dest.name == "grasp_lift-allegro-dense"
    files = {p.name for p in dest.iterdir()}
    assert {".hydra", "model_1.pt", "curve.csv", "best.json"} <= files
    assert sum(p.stat().st_size for p in dest.rglob("*") if p.is_file()) < 2 * 1024 * 1024
    saved = torch.load(dest / "model_1.pt", weights_only=False)
    assert "optimizer_state_dict" not in saved and "obs_normalizer._mean" in saved["actor_state_dict"]
    assert len(open(dest / "curve.csv").readlines()) == 1 + 2
    # the same run again does not replace it; a worse score is refused too
    assert keep_best(run.run_dir, models)[1] is False
    best = json.loads((dest / "best.json").read_text())
    best["score"] = [1.0, 1.0, 0.0]
    (dest / "best.json").write_text(json.dumps(best))
    assert keep_best(run.run_dir, models)[1] is False
    # trackrl.play treats it as a run folder
    out = play(compose("play", [f"run={dest}", "steps=3", "num_envs=2", "worlds=1", "device=cpu", "video=false"]),
               out_dir=tmp_path / "play")
    assert out.summary["iteration"] == 1
    # and trackrl.run continues it (the optimiser restarts)
    cont = tmp_path / "cont"
    shutil.copytree(dest, cont)
    more = train(compose("run", SMALL_RUN + ["reward=dense", "agent.max_iterations=3", "resume=true"]), run_dir=cont)
    assert more.resumed_from == 1 and more.iterations == 3 and [r["iteration"] for r in more.curves] == [0, 1, 2]
