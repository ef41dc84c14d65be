"""``python -m trackrl.run`` as a user calls it: Hydra multirun folders and one-line errors."""

from __future__ import annotations

import os
import subprocess
import sys

from trackrl_core.artifacts import Artifact

TINY = ["num_envs=4", "episode_length=20", "agent.num_steps_per_env=4", "agent.minibatch_size=16",
        "agent.max_iterations=1", "agent.actor.hidden_dims=[32,32]", "agent.critic.hidden_dims=[32,32]",
        "eval.steps=2", "device=cpu"]


def _run(args, cwd):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "trackrl.run", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_multirun_gives_one_folder_and_run_mcap_per_job(tmp_path):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    p = _run(["-m", "reward=dense,task", "seed=0", *TINY, f"hydra.sweep.dir={tmp_path}"], root)
    assert p.returncode == 0, p.stderr[-2000:]
    jobs = sorted(d.name for d in tmp_path.iterdir() if d.is_dir())
    assert jobs == ["0-dense-seed0", "1-task-seed0"]
    for job in jobs:
        art = Artifact(tmp_path / job / "run.mcap", stage="run", schema_version=1)
        assert art.meta.config["reward"]["task_terms"]                     # the job's own preset
        assert list((tmp_path / job).glob("events.out.tfevents.*")) and (tmp_path / job / "model_0.pt").exists()
    assert "TensorBoard:" in p.stdout

    # A sweep launched again into the same folder with another config: Hydra rewrites each job's
    # .hydra/ before the job can refuse; the refused job puts the run's own record back.
    job = tmp_path / "0-dense-seed0"
    record = {f.name: f.read_bytes() for f in sorted((job / ".hydra").iterdir())}
    p = _run(["-m", "reward=dense", "seed=0", *TINY, "agent.actor.hidden_dims=[16,16]",
              f"hydra.sweep.dir={tmp_path}"], root)
    assert p.returncode != 0 and "belongs to another config" in p.stderr and "Traceback" not in p.stderr
    assert {f.name: f.read_bytes() for f in sorted((job / ".hydra").iterdir())} == record
    assert b"hidden_dims=[16,16]" not in (job / ".hydra" / "overrides.yaml").read_bytes().replace(b"'", b"")


def test_cli_errors_are_one_line(tmp_path):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    p = _run(["resume=true", f"hydra.run.dir={tmp_path / 'nothing_here'}", *TINY], root)
    assert p.returncode == 2 and "error: resume=true but" in p.stderr and "Traceback" not in p.stderr
    p = _run(["reward=nope", *TINY], root)
    assert p.returncode != 0 and "reward" in p.stderr and "nope" in p.stderr
