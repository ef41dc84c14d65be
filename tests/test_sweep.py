"""The paper's experiment sweeps as Hydra configs, and one whole smoke sweep through the report.

`python -m trackrl.run -m +experiment=paper_baselines_smoke` in a subprocess (Hydra's multirun with
the basic launcher; 5 methods x 2 seeds at scale=smoke on the session's small synthetic data), then
`trackrl.report` on its folder. ~1 min on the 2-core box once the warp kernels are cached.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose as hydra_compose
from hydra import initialize_config_dir

from runners.report import write_report
from trackrl_core.stage import CONF_DIR

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = {"paper_tasks": ({"task": 4, "reward": 3, "seed": 3}, "allegro"),
          "paper_embodiments": ({"robot": 3, "reward": 3, "seed": 3}, "allegro"),
          "paper_baselines": ({"reward": 5, "seed": 3}, "allegro")}


def _hydra_cfg(overrides):
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        return hydra_compose("run", overrides, return_hydra_config=True)


@pytest.mark.parametrize("name", sorted(SWEEPS))
def test_experiment_sweeps_compose(name):
    sizes, robot = SWEEPS[name]
    c = _hydra_cfg([f"+experiment={name}"])
    params = {k: str(v).split(",") for k, v in c.hydra.sweeper.params.items()}
    assert {k: len(v) for k, v in params.items()} == sizes
    assert c.robot.name == robot and c.experiment == name
    if name == "paper_baselines":
        assert params["reward"] == ["ours", "amp", "dapg", "amp_dense", "dapg_dense"] and c.task.name == "grasp_lift"
    smoke = _hydra_cfg([f"+experiment={name}_smoke"])
    assert smoke.num_envs == 4 and smoke.agent.max_iterations == 2 and smoke.hydra.sweeper.params.seed == "0,1"
    assert {k for k in smoke.hydra.sweeper.params} == set(sizes)


def test_every_sweep_reward_preset_composes():
    scales = {"ours": 0.1, "dense": 0.01, "task": 0.1, "amp": 0.1, "amp_dense": 0.01, "dapg": 0.1, "dapg_dense": 0.01}
    for reward, scale in scales.items():   # the released code's reward scales (conf/reward/*.yaml)
        assert _hydra_cfg([f"reward={reward}"]).reward.scale == scale


def test_slurm_launcher_needs_the_submitit_plugin():
    text = (CONF_DIR / "hydra" / "launcher" / "slurm.yaml").read_text()
    assert text.startswith("# @package hydra.launcher") and "- submitit_slurm" in text
    try:
        import hydra_plugins.hydra_submitit_launcher  # noqa: F401
    except ImportError:
        from hydra.errors import MissingConfigException

        with pytest.raises(MissingConfigException, match="submitit_slurm"):
            _hydra_cfg(["hydra/launcher=slurm"])
    else:  # the plugin is installed: the config composes onto its SlurmLauncher
        c = _hydra_cfg(["hydra/launcher=slurm"])
        assert "SlurmLauncher" in c.hydra.launcher._target_ and c.hydra.launcher.gpus_per_node == 1


def test_smoke_sweep_end_to_end_through_the_report(human_motion_overrides, human_motion_artifact, tmp_path):
    sweep = tmp_path / "paper_baselines_smoke"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    # episodes of one iteration's 4 steps: the last iteration ends an episode in every world, so every
    # run has a final success (the smoke scale's 20-step episodes left that to the random start phases)
    cmd = [sys.executable, "-m", "trackrl.run", "-m", "+experiment=paper_baselines_smoke",
           f"hydra.sweep.dir={sweep}", "episode_length=4", *human_motion_overrides]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    jobs = sorted(p.name for p in sweep.iterdir() if p.is_dir())
    assert len(jobs) == 10 and all((sweep / j / "run.mcap").exists() for j in jobs)
    rep = write_report(sweep)
    assert rep.failed == [] and len(rep.runs) == 10
    assert {(r.method, r.seed) for r in rep.runs} == {(m, s) for m in ("ours", "amp", "dapg", "amp_dense", "dapg_dense")
                                                       for s in (0, 1)}
    for label in ("Ours", "AMP", "DAPG", "AMP with dense reward", "DAPG with dense reward"):
        assert f"| {label}" in rep.table
    assert rep.table.count("(n=2)") == 5 and "grasp_lift · allegro" in rep.table
    assert rep.png.exists() and rep.png.stat().st_size > 10_000
    print(rep.table)
