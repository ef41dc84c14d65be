"""Faults of a relaunch, a refusal and a command's values (issue 32's classes), in process and small:
two runs never share a folder, a refusal leaves the folder as it found it, stage 2 keeps its good
backup, a ``+key`` no code reads, seeds and devices of every command, misleading lines, where play
writes, a sweep's failed job, the learning check's gate. ``benchmarks/fault_cases.py`` runs the same
classes as commands."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from runners import launch, resume
from runners.relaunch import restore_run_overrides
from trackrl_core.errors import ConfigError, TrackrlError
from trackrl_core.stage import check_added_keys, compose, to_dict
from trackrl_core.validation import validate

REPO = Path(__file__).resolve().parents[1]


def _saved_run(folder: Path, overrides: list[str]) -> Path:
    (folder / ".hydra").mkdir(parents=True)
    OmegaConf.save(compose("run", overrides), folder / ".hydra" / "config.yaml")
    OmegaConf.save(OmegaConf.create(overrides), folder / ".hydra" / "overrides.yaml")
    return folder


def test_a_relaunch_never_mixes_two_runs(tmp_path):
    folder = _saved_run(tmp_path / "run", ["scale=smoke", "resume=false"])
    args = restore_run_overrides([f"hydra.run.dir={folder}"], log=lambda s: None)
    assert "scale=smoke" in args and not any(a.startswith("resume=") for a in args)   # resume=auto continues
    assert resume.plan(False, folder, {}).checkpoint is False                          # no run there yet
    for it in (0, 5):
        (folder / f"model_{it}.pt").write_bytes(b"x")
    with pytest.raises(ConfigError, match=r"resume=false: .* holds a run \(model_0.pt, model_5.pt\); .*mix two"):
        resume.plan(False, folder, {})
    resume.one_run(folder, folder / "model_5.pt")                                      # one run: accepted
    later = time.time() + 10                                  # a model_3.pt of a run started over, written later
    (folder / "model_3.pt").write_bytes(b"x")
    os.utime(folder / "model_3.pt", (later, later))
    with pytest.raises(ConfigError, match=r"mixes two runs: model_3.pt written after model_5.pt"):
        resume.one_run(folder, folder / "model_5.pt")


def test_stage2_resumed_from_the_backup_keeps_it(tmp_path):
    from predictor.fit import load_checkpoint, previous_checkpoint, save_checkpoint

    lin = torch.nn.Linear(4, 4)
    opt = torch.optim.SGD(lin.parameters(), lr=0.1)
    sched = torch.optim.lr_scheduler.StepLR(opt, 1)
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, lin, opt, sched, 1, 10, [])
    save_checkpoint(path, lin, opt, sched, 2, 20, [])           # epoch 1's is the backup now
    path.write_bytes(path.read_bytes()[:100])                   # the newest one torn
    logs = []
    ck, where = load_checkpoint(path, "cpu", logs.append)
    assert where == previous_checkpoint(path) and ck["epoch"] == 1 and "skipping unreadable" in logs[0]
    save_checkpoint(path, lin, opt, sched, 3, 30, [])           # the next save must not rotate the torn file
    assert torch.load(previous_checkpoint(path), weights_only=False)["epoch"] == 1
    assert torch.load(path, weights_only=False)["epoch"] == 3 and (tmp_path / "checkpoint.unreadable.pt").exists()


def test_a_launch_refused_while_its_env_is_built_leaves_the_folder_as_it_found_it(tmp_path):
    from runners.train import train

    folder = tmp_path / "run"
    (folder / ".hydra").mkdir(parents=True)                     # what Hydra wrote for this first launch
    (folder / ".hydra" / "config.yaml").write_text("seed: 0\n")
    with pytest.raises(TrackrlError, match="num_envs=100000000"):
        train(compose("run", ["scale=smoke", "reward=task", "device=cpu", "num_envs=100000000",
                              f"artifacts_dir={tmp_path / 'art'}"]), run_dir=folder)
    assert sorted(p.name for p in folder.iterdir()) == []       # no record: the corrected command is a first launch


def test_a_key_added_with_plus_that_no_code_reads_is_refused_by_name():
    with pytest.raises(TrackrlError, match=r"\+agent.max_iteration=3: .*did you mean agent.max_iterations\?"):
        check_added_keys("run", ["+agent.max_iteration=3"])
    with pytest.raises(TrackrlError, match=r"\+steps_=3"):
        check_added_keys("play", ["run=x", "+steps_=3"])
    with pytest.raises(TrackrlError, match="max_iteration"):
        check_added_keys("run", ["-m", "seed=0,1", "+agent.max_iteration=3"])          # a sweep's too
    for fine in (["+experiment=paper_tasks_smoke"], ["+reward.terms.reach={func: 'envs.rewards:reach', weight: 1}"],
                 ["+task.pregrasp.fraction=0.5"]):                                   # a group, a new term, a task key
        check_added_keys("run", fine)


@pytest.mark.parametrize("config,groups,key", [
    ("run", "STAGE3", "seed"), ("play", "PLAY_COMMAND", "seed"), ("data_pipeline", "STAGE1", "preprocess.split.seed"),
    ("predictor_train", "STAGE2", "predictor.train.seed"), ("run", "STAGE3", "task.cloud_seed")])
def test_a_seed_beyond_32_bits_is_one_line(config, groups, key):
    from trackrl_core import config_schema

    with pytest.raises(ConfigError, match=rf"{key}=4294967296: expected an integer >= 0, <= 4294967295"):
        validate(compose(config, [f"{key}=4294967296"]), getattr(config_schema, groups), probe=False)
    validate(compose(config, [f"{key}=4294967295"]), getattr(config_schema, groups), probe=False)


def test_every_commands_device_is_checked(monkeypatch):
    from runners.distributed import RankInfo, rank_seed
    from trackrl_core.config_schema import PLAY_COMMAND, RETARGET_COMMAND
    from trackrl_core.devices import resolve_device

    for config, groups in (("retarget", RETARGET_COMMAND), ("play", PLAY_COMMAND)):
        with pytest.raises(ConfigError, match="device='tpu': expected auto, cpu, cuda or cuda:N"):
            validate(compose(config, ["device=tpu"]), groups, probe=False)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)   # a CPU box, also on a CUDA host
    with pytest.raises(ConfigError, match="device=cuda: CUDA is not available"):
        resolve_device("cuda")
    assert rank_seed(2**32 - 1, RankInfo(world_size=8, rank=7, local_rank=7)) < 2**32


def test_trackrl_artifacts_a_file_or_empty_says_so_and_names_the_variable(tmp_path, monkeypatch):
    from trackrl_core.config_schema import STAGE1

    (tmp_path / "f").write_text("x")
    monkeypatch.setenv("TRACKRL_ARTIFACTS", str(tmp_path / "f"))
    with pytest.raises(ConfigError, match=r"is a file, not a folder \(set by the environment variable TRACKRL_ARTIFACTS"):
        validate(compose("data_pipeline", []), STAGE1)
    monkeypatch.setenv("TRACKRL_ARTIFACTS", "")
    with pytest.raises(ConfigError, match=r"artifacts_dir='': expected a non-empty string \(set by the .*TRACKRL_ARTIFACTS"):
        validate(compose("data_pipeline", []), STAGE1)


def test_a_sweep_goes_on_past_a_failed_job_and_the_report_lists_it(tmp_path, capsys):
    from runners.report import _why_missing, find_runs

    sweep = tmp_path / "sweep"
    bad, ok = sweep / "0-ours-seed0", tmp_path / "elsewhere" / "run"
    bad.mkdir(parents=True)
    ok.mkdir(parents=True)
    (ok / "run.mcap").write_bytes(b"x")
    (sweep / "1-ours-seed1").symlink_to(ok, target_is_directory=True)   # a run kept elsewhere, linked in
    (sweep / "loop").symlink_to(sweep, target_is_directory=True)        # and a link back up: walked once
    before = dict(launch._sweep, failed=list(launch._sweep["failed"]))
    try:
        with launch.sweep_job(bad, multirun=True):
            raise ConfigError("num_envs=0: expected an integer >= 1")
        assert launch.sweep_summary() == 2 and "1 of the sweep's" in capsys.readouterr().err
    finally:
        launch._sweep.update(before)
    assert find_runs(sweep) == [bad, sweep / "1-ours-seed1"]
    assert _why_missing(bad) == "refused: num_envs=0: expected an integer >= 1"
    with launch.sweep_job(bad, multirun=False), pytest.raises(ConfigError):   # a single run: raised as before
        raise ConfigError("x")


def test_play_never_writes_into_the_repositorys_models_and_best_json_names_the_run(tmp_path):
    from runners.best_model import run_command
    from runners.play import KEPT_MODELS, default_out

    out = default_out(KEPT_MODELS / "grasp_lift-allegro-ours")
    assert out.parts[:3] == ("outputs", "play", "grasp_lift-allegro-ours") and KEPT_MODELS not in out.resolve().parents
    assert default_out(tmp_path).parent == tmp_path / "play"
    folder = _saved_run(tmp_path / "r", ["scale=smoke", "seed=3"])
    (folder / ".hydra" / "overrides.yaml").write_text(f"- scale=smoke\n- seed=3\n- hydra.run.dir={folder}\n")
    assert run_command(folder) == "python -m trackrl.run scale=smoke seed=3"          # no machine path
    for kept in KEPT_MODELS.glob("*/best.json"):
        meta = json.loads(kept.read_text())
        assert "from" not in meta and meta["run"] and meta["command"] and not meta["command"].startswith("/")


def test_a_kept_policy_continues_on_the_predictor_kept_beside_it(tmp_path):
    from runners.train import with_kept_predictor

    c = to_dict(compose("run", ["scale=smoke"]))
    assert with_kept_predictor(c, tmp_path) is c                        # nothing kept: the cache's Π_h
    (tmp_path / "predictor.mcap").write_bytes(b"x")
    got = with_kept_predictor(c, tmp_path)
    assert got["reward"]["commands"]["pi_h"]["artifact"] == str(tmp_path / "predictor.mcap")
    assert c["reward"]["commands"]["pi_h"]["artifact"] is None          # what the checkpoints record: unchanged


def test_stage2_on_a_cpu_says_what_it_costs_before_it_starts(human_motion_artifact):
    from predictor.build import warn_cost
    from predictor.data import load_motion

    data, said = load_motion(human_motion_artifact), []
    for preset in ("paper", "tiny"):
        warn_cost(to_dict(compose("predictor_train", [f"predictor={preset}"]))["predictor"], data,
                  torch.device("cpu"), said.append)
    assert len(said) == 1 and "19.1 M parameters" in said[0] and "predictor=tiny" in said[0] and "scale=demo" in said[0]


def test_the_learning_checks_gate_sees_past_a_nan_first_row():
    sys.path[:0] = [str(REPO / "benchmarks")]
    try:
        from learning_check import swing
    finally:
        del sys.path[:1]
    s = swing([float("nan"), 300, 100, 400, 100])
    assert s["start"] == 300 and s["approach_it"] == 2 and s["excursion"] == 400
    blind = swing([float("nan")] * 3)
    assert not (blind["end"] <= 120 and blind["excursion"] <= 250)     # no distance at all: the gate fails


@pytest.mark.parametrize("spoil,named", [("config.yaml", "config.yaml is not readable"),
                                         ("overrides.yaml", "overrides.yaml is missing")])
def test_a_damaged_saved_record_is_one_line_naming_the_file(tmp_path, spoil, named):
    """Unreadable YAML was a traceback; a missing overrides.yaml passed the defaults off as the run's values."""
    folder = _saved_run(tmp_path / "run", ["scale=smoke", f"artifacts_dir={tmp_path / 'art'}"])
    assert restore_run_overrides([f"hydra.run.dir={folder}"], log=lambda s: None)   # intact: restored
    if spoil == "config.yaml":
        (folder / ".hydra" / "config.yaml").write_text("num_envs: [unclosed\n  agent: {\n")
    else:
        (folder / ".hydra" / "overrides.yaml").unlink()
    before = {p: p.stat().st_mtime_ns for p in folder.rglob("*")}
    with pytest.raises(ConfigError, match=named) as e:
        restore_run_overrides([f"hydra.run.dir={folder}"], log=lambda s: None)
    assert str(folder) in str(e.value) and "\n" not in str(e.value)
    assert {p: p.stat().st_mtime_ns for p in folder.rglob("*")} == before


def test_a_refused_relaunch_leaves_the_runs_log_as_it_was(tmp_path):
    """Hydra's logging appends to <run>/run.log before the refusal: cut back, mtime and all."""
    import subprocess

    folder = _saved_run(tmp_path / "run", ["scale=smoke", f"artifacts_dir={tmp_path / 'art'}"])
    (folder / "model_0.pt").write_bytes(b"a checkpoint")
    (folder / "run.log").write_text("the run's own log\n")
    os.utime(folder / "run.log", ns=(10**18, 10**18))
    dirs = {d: d.stat().st_mtime_ns for d in (folder, folder / ".hydra")}
    p = subprocess.run([sys.executable, "-m", "trackrl.run", f"hydra.run.dir={folder}", "resume=false"], cwd=REPO,
                       env={**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 2 and "mix two runs" in p.stderr and "Traceback" not in p.stderr, p.stderr[-2000:]
    assert (folder / "run.log").read_text() == "the run's own log\n"
    assert (folder / "run.log").stat().st_mtime_ns == 10**18
    assert {d: d.stat().st_mtime_ns for d in dirs} == dirs   # the record put back, the folders' mtimes too


def test_an_artifact_given_as_a_folder_says_so(tmp_path):
    from trackrl_core.artifacts import Artifact
    from trackrl_core.errors import ArtifactError

    with pytest.raises(ArtifactError, match="is a folder, not an artifact"):
        Artifact(tmp_path)


def test_a_read_only_cache_miss_names_the_variable_that_chose_the_folder(tmp_path, monkeypatch):
    from trackrl_core import atomic
    from trackrl_core.errors import TrackrlError

    monkeypatch.setenv("TRACKRL_ARTIFACTS", str(tmp_path))
    monkeypatch.setattr(atomic.os, "access", lambda p, mode: False)    # as a read-only mount (root writes anyway)
    with pytest.raises(TrackrlError, match=r"read-only \(artifacts_dir set by the environment variable TRACKRL_ARTIFACTS"):
        atomic.prepare_folder(tmp_path / "predictor" / "key", "predictor")
    monkeypatch.setenv("TRACKRL_ARTIFACTS", str(tmp_path / "elsewhere"))
    with pytest.raises(TrackrlError) as e:
        atomic.prepare_folder(tmp_path / "predictor" / "key", "predictor")
    assert "TRACKRL_ARTIFACTS" not in str(e.value)


def test_pi_h_artifact_given_as_a_folder_is_refused_by_key_before_any_work(tmp_path):
    from trackrl_core.config_schema import STAGE3
    from trackrl_core.errors import ConfigError
    from trackrl_core.validation import validate

    cfg = compose("run", [f"reward.commands.pi_h.artifact={tmp_path}", f"artifacts_dir={tmp_path / 'art'}"])
    with pytest.raises(ConfigError, match=r"reward.commands.pi_h.artifact=.*is a folder, not a file"):
        validate(cfg, STAGE3)
