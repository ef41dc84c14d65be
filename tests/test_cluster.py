"""Sweeps through Hydra's submitit launcher (``pip install 'trackrl[cluster]'``; `make install` has it).

``hydra/launcher=local`` is submitit's local executor: each job is a process run by submitit's job
machinery, as on Slurm. A 2-job subset of paper_baselines_smoke (reward=task,dense; 40 iterations at
scale=smoke) runs through it; one job gets submitit's checkpoint signal (SIGUSR2) mid-training, and
submitit requeues it: it ends with the full iteration count and one continuous curve. The report
reads the sweep while the jobs run and after. ~30 s on the 2-core box once warp's kernels are cached.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from trackrl_core.artifacts import Artifact
from runners.report import write_report

ROOT = Path(__file__).resolve().parents[1]
ITERATIONS = 40
pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason="pip install 'trackrl[cluster]' (make install does)")


def test_local_launcher_config_composes_onto_submitit():
    from hydra import compose, initialize_config_dir

    from trackrl_core.stage import CONF_DIR

    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        c = compose("run", ["hydra/launcher=local"], return_hydra_config=True)
    assert c.hydra.launcher._target_.endswith("submitit_launcher.LocalLauncher") and c.hydra.launcher.gpus_per_node == 0
    assert c.resume == "auto"


def _trainer_pid(run_dir: Path) -> int:
    """The training process of a run: TensorBoard names its event file ``...tfevents.<time>.<host>.<pid>.<n>``."""
    return int(next(run_dir.glob("events.out.tfevents.*")).name.split(".")[-2])


def test_local_sweep_requeues_a_signalled_job_which_resumes_and_the_report_reads_it(tmp_path):
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "trackrl.run", "-m", "hydra/launcher=local", "+experiment=paper_baselines_smoke",
           "reward=task,dense", "seed=0", f"agent.max_iterations={ITERATIONS}",
           "agent.save_interval=1000", f"hydra.sweep.dir={sweep}"]   # periodic checkpoints: model_0.pt only
    log = open(tmp_path / "sweep.log", "w")
    proc = subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"}, stdout=log,
                            stderr=subprocess.STDOUT)
    job = sweep / "0-grasp_lift-allegro-task-seed0"
    try:
        deadline = time.time() + 300
        while not (job / "model_0.pt").exists():   # iteration 1 is under way
            assert proc.poll() is None and time.time() < deadline, (tmp_path / "sweep.log").read_text()[-3000:]
            time.sleep(0.02)
        os.kill(_trainer_pid(job), signal.SIGUSR2)
        running = write_report(sweep)                # while both jobs run (or the first restarts)
        assert len(running.runs) + len(running.failed) == 2
        assert any(f.run_dir == job and "still running" in f.reason for f in running.failed)
        assert proc.wait(timeout=300) == 0, (tmp_path / "sweep.log").read_text()[-3000:]
    finally:
        if proc.poll() is None:
            proc.kill()
    logs = "".join(p.read_text() for p in sweep.glob(".submitit/*/*_log.*"))
    assert "Caught signal SIGUSR2" in logs and "Requeued job" in logs
    assert len(list(job.glob("events.out.tfevents.*"))) == 2            # two processes trained this run
    summary = next(Artifact(job / "run.mcap", stage="run", schema_version=1).messages("/run/summary"))
    stopped = summary["resumed_from"]         # the iteration the signal let finish, checkpointed at the stop
    assert summary["iterations"] == ITERATIONS and 1 <= stopped < ITERATIONS - 1
    assert sorted(p.name for p in job.glob("model_*.pt")) == sorted(f"model_{i}.pt" for i in (0, stopped, ITERATIONS - 1))
    rep = write_report(sweep)
    assert rep.failed == [] and sorted((r.method, r.iterations) for r in rep.runs) == [("dense", ITERATIONS),
                                                                                       ("task", ITERATIONS)]
    for r in rep.runs:                            # one continuous curve each: every iteration once, in order
        assert list(r.steps) == [(i + 1) * r.steps[0] for i in range(ITERATIONS)]
