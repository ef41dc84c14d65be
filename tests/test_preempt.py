"""Preemption-safe runs (trackrl_core/preempt.py, runners/resume.py), in process on CPU.

A stop signal mid-training ends a PPO run after its current iteration with a checkpoint and exit
status 128 + signal; launched again with the same config in the same folder (resume: auto, the
default) it continues to the full iteration count; launched once more it does not train again. A
folder holding another config's run is refused. Stage 2 stops after its current epoch the same way.
The signal goes through the real handler: the process signals itself from inside the env step.
"""

from __future__ import annotations

import os
import signal

import pytest
import torch

from runners.runner import InstrumentedEnv
from runners.train import train
from trackrl_core import preempt
from trackrl_core.errors import ConfigError
from predictor import fit as predictor_fit
from predictor.data import load_motion
from trackrl_core.stage import compose, to_dict

torch.set_num_threads(1)
RUN = ["scale=smoke", "reward=task", "agent.max_iterations=5", "eval.steps=2", "device=cpu"]


def _files(folder):
    return {p.name: p.stat().st_mtime_ns for p in folder.iterdir()}


def _signal_during_step(monkeypatch, step: int, signum: int) -> None:
    real, calls = InstrumentedEnv.step, {"n": 0}

    def step_then_signal(self, actions):
        calls["n"] += 1
        if calls["n"] == step:
            os.kill(os.getpid(), signum)
        return real(self, actions)
    monkeypatch.setattr(InstrumentedEnv, "step", step_then_signal)


def test_sigterm_checkpoints_then_relaunches_resume_and_a_finished_run_is_not_trained_again(monkeypatch, tmp_path):
    steps = to_dict(compose("run", RUN))["agent"]["num_steps_per_env"]
    _signal_during_step(monkeypatch, steps + 2, signal.SIGTERM)           # in iteration 1 of 0..4
    with pytest.raises(SystemExit) as stop:
        with preempt.stop_on_signals():
            train(compose("run", RUN), run_dir=tmp_path)
    assert stop.value.code == 128 + signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL             # handlers restored
    assert sorted(p.name for p in tmp_path.glob("model_*.pt")) == ["model_0.pt", "model_1.pt"]
    assert not (tmp_path / "run.mcap").exists() and not list(tmp_path.glob("*.tmp"))
    monkeypatch.undo()

    with pytest.raises(ConfigError, match=r"another config \(differs in seed\)"):
        train(compose("run", RUN + ["seed=1"]), run_dir=tmp_path)          # refused before any work

    done = train(compose("run", RUN), run_dir=tmp_path)                    # relaunch: no resume=true typed
    assert done.resumed_from == 1 and done.iterations == 5
    assert [r["iteration"] for r in done.curves] == [0, 1, 2, 3, 4]        # one continuous curve
    assert [r["agent_steps"] for r in done.curves] == [(i + 1) * steps * 4 for i in range(5)]
    assert done.artifact.exists()

    before = _files(tmp_path)
    again = train(compose("run", RUN), run_dir=tmp_path)
    assert _files(tmp_path) == before                                      # nothing trained or written
    assert again.iterations == 5 and again.resumed_from == 1 and again.artifact == done.artifact
    assert [r["iteration"] for r in again.curves] == [0, 1, 2, 3, 4] and again.eval == done.eval
    with pytest.raises(ConfigError, match=r"a finished run\) belongs to another config \(differs in eval.steps\)"):
        train(compose("run", RUN + ["eval.steps=1"]), run_dir=tmp_path)
    before = _files(tmp_path)
    with pytest.raises(ConfigError, match=r"resume=false: .* holds a run \(model_0.pt, .*mix two runs"):
        train(compose("run", RUN + ["resume=false", "agent.max_iterations=1", "eval.steps=0"]), run_dir=tmp_path)
    assert _files(tmp_path) == before                                      # never two runs in one folder
    assert train(compose("run", RUN + ["resume=false", "agent.max_iterations=1", "eval.steps=0"]),
                 run_dir=tmp_path / "new").iterations == 1                 # resume=false: a fresh folder


def test_bad_resume_value_is_one_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="resume='sometimes': expected one of auto, true, false"):
        train(compose("run", RUN + ["resume=sometimes"]), run_dir=tmp_path)


def test_stage2_stops_within_a_step_and_continues_with_the_same_draws(human_motion_artifact,
                                                                     human_motion_overrides, monkeypatch, tmp_path):
    pcfg = to_dict(compose("predictor_train", human_motion_overrides + [
        "predictor=tiny", "predictor.model.context=4", "predictor.model.hidden=32", "predictor.model.pointnet=[16,32]",
        "predictor.train.window=16", "predictor.train.batch_size=8", "predictor.train.warmup_steps=10",
        "predictor.train.epochs=3", "predictor.train.checkpoint_every=3"]))["predictor"]
    motion, ckpt, cpu = load_motion(human_motion_artifact), tmp_path / "checkpoint.pt", torch.device("cpu")
    real = predictor_fit.compute_loss
    _, whole, _ = predictor_fit.train_predictor(pcfg, motion, tmp_path / "whole.pt", device=cpu, progress=False,
                                                log=lambda s: None)          # the same training, not stopped
    per_epoch = whole[0]["step"]
    assert per_epoch >= 2                                # else no stop inside an epoch is possible

    def loss_then_signal(*a, **k):  # the first training step of epoch 0
        monkeypatch.setattr(predictor_fit, "compute_loss", real)
        os.kill(os.getpid(), signal.SIGINT)              # Ctrl-C: the same stop as a scheduler's signal
        return real(*a, **k)
    monkeypatch.setattr(predictor_fit, "compute_loss", loss_then_signal)
    with pytest.raises(SystemExit) as stop:
        with preempt.stop_on_signals():
            predictor_fit.train_predictor(pcfg, motion, ckpt, device=cpu, progress=False, log=lambda s: None)
    assert stop.value.code == 128 + signal.SIGINT and not [p for p in tmp_path.iterdir() if ".tmp" in p.name]
    saved = torch.load(ckpt, weights_only=False)       # stopped after step 1 of epoch 0, not at its end
    assert saved["epoch"] == 0 and saved["step"] == 1 and saved["history"] == [] and saved["within"]["batch"] == 1
    _, history, timing = predictor_fit.train_predictor(pcfg, motion, ckpt, device=cpu, progress=False,
                                                         log=lambda s: None)
    assert [h["epoch"] for h in history] == [0, 1, 2] and timing["steps_run"] == 3 * per_epoch - 1
    assert [h["train_loss"] for h in history] == [h["train_loss"] for h in whole]   # the same draws, batch for batch
