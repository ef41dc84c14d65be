"""Faults of a run, not of a value (benchmarks/bad_inputs.py runs them as commands too): two jobs in one
run folder (trackrl_core/run_lock.py), Ctrl-C (trackrl_core/preempt.py), a full disk and killed writers
(trackrl_core/atomic.py), a refused launch undone (runners/launch.py), a quoted non-ASCII hydra.run.dir.

The other job holding a folder is a real second process (a lock of this process is re-entrant); a full
disk is injected where the temporary files are opened (``trackrl_core.atomic._open``)."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from runners import launch
from runners.relaunch import restore_run_overrides
from trackrl_core import atomic, run_lock
from trackrl_core.artifacts import ArtifactWriter
from trackrl_core.cache import cached
from trackrl_core.errors import TrackrlError
from trackrl_core.stage import compose

REPO = Path(__file__).resolve().parents[1]
HOLD = ("import sys; from trackrl_core import run_lock; run_lock.acquire(sys.argv[1], log=lambda s: None); "
        "print('held', flush=True); sys.stdin.read()")


@pytest.fixture
def other_job(tmp_path):
    """Start another process that locks a folder (``other_job(folder)``); killed at the end."""
    procs = []

    def start(folder: Path) -> subprocess.Popen:
        p = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], cwd=REPO, stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(REPO)})
        procs.append(p)
        assert p.stdout.readline().strip() == "held"
        return p
    yield start
    for p in procs:
        p.kill()
        p.wait()


def _listing(folder: Path) -> dict:
    return {p.relative_to(folder): p.stat().st_mtime_ns for p in folder.rglob("*")}


def test_second_launch_into_a_running_jobs_folder_is_refused_writing_nothing(other_job, tmp_path):
    folder = tmp_path / "run"
    job = other_job(folder)
    before = _listing(folder)
    with pytest.raises(run_lock.RunFolderBusy, match=rf"in use: a job still runs there \(pid {job.pid} on "):
        with launch.guard([f"hydra.run.dir={folder}", "scale=smoke"]):
            pass
    sweep_job = folder.parent / "sweep" / "0-ours-seed0"
    other_job(sweep_job)
    with pytest.raises(run_lock.RunFolderBusy, match="its job folder 0-ours-seed0 is in use"):
        with launch.guard(["-m", f"hydra.sweep.dir={sweep_job.parent}", "seed=0,1"]):
            pass
    assert _listing(folder) == before                         # not even a lock file of ours

    job.kill()                                                # SIGKILL: its lock file stays, its flock goes
    job.wait()
    logs = []
    assert run_lock.acquire(folder, log=logs.append)
    try:
        assert len(logs) == 1 and f"stale lock of pid {job.pid} " in logs[0] and "taking it over" in logs[0]
        assert run_lock.held(folder) and run_lock.holder(folder)["pid"] == os.getpid()   # ours now
    finally:
        run_lock.release(folder)
    assert not (folder / run_lock.LOCK_NAME).exists()         # released at the end: no lock file left


def test_a_refused_sweep_job_puts_the_running_jobs_record_back(other_job, tmp_path):
    from runners.train import train

    folder = tmp_path / "job"
    (folder / ".hydra.accepted").mkdir(parents=True)
    (folder / ".hydra.accepted" / "config.yaml").write_text("seed: 0\n")
    (folder / ".hydra").mkdir()
    (folder / ".hydra" / "config.yaml").write_text("seed: 1\n")  # what the relaunch's Hydra wrote
    other_job(folder)
    with pytest.raises(run_lock.RunFolderBusy):
        train(compose("run", ["scale=smoke"]), run_dir=folder)
    assert (folder / ".hydra" / "config.yaml").read_text() == "seed: 0\n"


def test_refused_first_launch_leaves_no_record_so_the_corrected_command_is_not_refused(tmp_path):
    folder = tmp_path / "fresh"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    p = subprocess.run([sys.executable, "-m", "trackrl.run", f"hydra.run.dir={folder}", "scale=smoke", "num_envs=0",
                        f"artifacts_dir={tmp_path / 'art'}"], cwd=REPO, env=env, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 2 and "Traceback" not in p.stderr and "num_envs=0" in p.stderr
    assert not folder.exists()                                # Hydra's .hydra/ and run.log removed, and the folder
    fixed = [f"hydra.run.dir={folder}", "scale=smoke"]
    assert restore_run_overrides(fixed, log=lambda s: None) == fixed   # an ordinary first launch


def test_quoted_non_ascii_run_dir_is_the_folder_hydra_uses(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    folder = tmp_path / "runs é" / "a b"
    (folder / ".hydra").mkdir(parents=True)
    over = ["scale=smoke", f"artifacts_dir={tmp_path / 'art'}"]
    OmegaConf.save(compose("run", over), folder / ".hydra" / "config.yaml")
    OmegaConf.save(OmegaConf.create(over), folder / ".hydra" / "overrides.yaml")
    typed = f"hydra.run.dir='{folder}'"
    args = restore_run_overrides([typed], log=lambda s: None)
    assert "scale=smoke" in args and args[-1] == typed       # the saved config restored, the path as typed
    with pytest.raises(TrackrlError, match=rf"relaunch of {folder} refused: 1 key\(s\) differ.*num_envs"):
        restore_run_overrides([typed, "num_envs=8"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs é"]   # no stray "'..." folder


class _FullDisk:
    """A temporary file on a disk that fills up after ``room`` bytes (or a Ctrl-C that comes then)."""

    def __init__(self, path, mode, room, error=None):
        self._f, self._room = open(path, mode), room
        self._error = error or OSError(errno.ENOSPC, "No space left on device")

    def write(self, data):
        if len(data) > self._room:
            raise self._error
        self._room -= len(data)
        return self._f.write(data)

    def __getattr__(self, name):
        return getattr(self._f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._f.close()


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.mark.parametrize("room", [0, 2000], ids=["at-once", "mid-file"])
def test_full_disk_is_one_line_naming_path_and_free_space_and_leaves_no_temp_file(tmp_path, monkeypatch, room):
    from predictor.fit import save_checkpoint

    monkeypatch.setattr(atomic, "_open", lambda p, m: _FullDisk(p, m, room))
    with pytest.raises(TrackrlError, match=rf"disk full writing {tmp_path / 'a.mcap'} .*: [0-9.]+ \w+ free there"):
        with ArtifactWriter(tmp_path / "a.mcap", stage="s", schema_version=1, config={}) as w:
            w.attach("blob", os.urandom(50_000))
    lin = torch.nn.Linear(64, 64)
    opt = torch.optim.SGD(lin.parameters(), lr=0.1)
    sched = torch.optim.lr_scheduler.StepLR(opt, 1)
    with pytest.raises(TrackrlError, match=r"disk full writing .*checkpoint.pt"):
        save_checkpoint(tmp_path / "checkpoint.pt", lin, opt, sched, 1, 1, [])
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_failing_commit_inside_exit_and_ctrl_c_mid_write_remove_the_temp_file(tmp_path, monkeypatch):
    real = os.replace

    def rename_fails(src, dst):
        raise OSError(errno.EXDEV, "Invalid cross-device link")
    monkeypatch.setattr(os, "replace", rename_fails)
    with pytest.raises(OSError, match="cross-device"):
        with ArtifactWriter(tmp_path / "a.mcap", stage="s", schema_version=1, config={}) as w:
            w.attach("blob", b"x")
    monkeypatch.setattr(os, "replace", real)
    assert _hidden(tmp_path) == [] and not (tmp_path / "a.mcap").exists()

    monkeypatch.setattr(atomic, "_open", lambda p, m: _FullDisk(p, m, 3, KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        atomic.write_bytes(tmp_path / "model_3.pt", b"weights")
    assert list(tmp_path.iterdir()) == []


def test_a_stage_start_sweeps_only_the_temp_files_of_dead_writers(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    folder = tmp_path / "human_motion" / "k"
    folder.mkdir(parents=True)
    mine = atomic.temp_path(folder / "human_motion.mcap")
    theirs = folder / f".human_motion.mcap.{atomic.HOST}.{dead.pid}.0123abcd.tmp"
    other_host = folder / f".human_motion.mcap.ffffff.{dead.pid}.0123abcd.tmp"
    old_dataset = folder / f".3f2a.{dead.pid}.tmp"            # an older trackrl's half-generated folder
    for p in (mine, theirs, other_host):
        p.write_bytes(b"partial")
    old_dataset.mkdir()
    (old_dataset / "pose.npz").write_bytes(b"x")
    if atomic.HOST == "ffffff":
        pytest.skip("this host's hash is the test's other host")

    def make(path):
        with ArtifactWriter(path, stage="human_motion", schema_version=1, config={}) as w:
            w.attach("blob", b"x")
    logs = []
    cached("human_motion", "k", tmp_path, make, schema_version=1, log=logs.append)
    assert sorted(p.name for p in folder.iterdir()) == sorted(["human_motion.mcap", mine.name, other_host.name])
    assert any("removed 2 temporary file(s) of interrupted writers" in s for s in logs)


RUN = ["scale=smoke", "reward=task", "agent.max_iterations=5", "eval.steps=2", "device=cpu"]


def test_ctrl_c_checkpoints_at_the_next_iteration_and_a_second_one_stops_at_once(monkeypatch, tmp_path, capfd):
    from runners.runner import InstrumentedEnv
    from runners.train import train
    from trackrl_core import preempt
    from trackrl_core.stage import to_dict, user_errors

    steps = to_dict(compose("run", RUN))["agent"]["num_steps_per_env"]
    real, calls = InstrumentedEnv.step, {"n": 0}
    at = {steps + 2: 1}                                      # in iteration 1 of 0..4: one Ctrl-C

    def step_then_interrupt(self, actions):
        calls["n"] += 1
        for _ in range(at.get(calls["n"], 0)):
            os.kill(os.getpid(), signal.SIGINT)
        return real(self, actions)
    monkeypatch.setattr(InstrumentedEnv, "step", step_then_interrupt)
    with pytest.raises(SystemExit) as stop:
        with preempt.stop_on_signals(), user_errors():
            train(compose("run", RUN), run_dir=tmp_path / "once")
    assert stop.value.code == 130 and signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert sorted(p.name for p in (tmp_path / "once").glob("model_*.pt")) == ["model_0.pt", "model_1.pt"]
    assert "Ctrl-C again stops at once" in capfd.readouterr().err

    calls["n"], at = 0, {steps + 2: 1, steps + 3: 1}           # a second Ctrl-C in the same iteration
    with pytest.raises(SystemExit) as stop:
        with preempt.stop_on_signals(), user_errors():
            train(compose("run", RUN), run_dir=tmp_path / "twice")
    err = capfd.readouterr().err
    assert stop.value.code == 130 and "Traceback" not in err and "stopped at once (a second Ctrl-C)" in err
    assert sorted(p.name for p in (tmp_path / "twice").iterdir() if p.name.endswith((".pt", ".tmp"))) == ["model_0.pt"]
    assert not (tmp_path / "twice" / run_lock.LOCK_NAME).exists()


def test_a_read_only_cache_serves_its_hits_and_a_miss_is_one_line(tmp_path, monkeypatch, capsys):
    from trackrl_core.validation import validate

    def make(path):
        with ArtifactWriter(path, stage="human_motion", schema_version=1, config={}) as w:
            w.attach("blob", b"x")
    cached("human_motion", "have", tmp_path, make, schema_version=1, log=lambda s: None)
    real = os.access      # (chmod does not stop root: the read-only mount is simulated)
    monkeypatch.setattr(os, "access", lambda p, mode: False if str(p).startswith(str(tmp_path)) else real(p, mode))
    validate(compose("data_pipeline", [f"artifacts_dir={tmp_path}"]), ["stage"])
    assert "is read-only: only artifacts already in it can be used" in capsys.readouterr().out
    assert cached("human_motion", "have", tmp_path, make, schema_version=1, log=lambda s: None).path.exists()
    folder = tmp_path / "human_motion"
    with pytest.raises(TrackrlError, match=rf"human_motion artifact miss is not in the cache .* {folder} is read-only"):
        cached("human_motion", "miss", tmp_path, make, schema_version=1, log=lambda s: None)


def test_a_real_full_disk_a_small_tmpfs(tmp_path):
    import shutil

    disk = tmp_path / "disk"
    disk.mkdir()
    if not shutil.which("mount") or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(disk)],
                                                   capture_output=True).returncode:
        pytest.skip("no tmpfs can be mounted here (the fault-injection tests above cover it)")
    try:
        with pytest.raises(TrackrlError, match=rf"disk full writing {disk / 'a.mcap'} .*: [0-9.]+ \w+ free there"):
            with ArtifactWriter(disk / "a.mcap", stage="s", schema_version=1, config={}) as w:
                w.attach("blob", os.urandom(200_000))
        assert list(disk.iterdir()) == []                 # the disk is as empty as before
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)


def test_the_benchmarks_fault_section_classifies_a_command(tmp_path):
    sys.path[:0] = [str(REPO / "benchmarks")]
    try:
        from bad_inputs import classify, run_command
        from fault_cases import FAULTS, Work
    finally:
        del sys.path[:1]
    case = next(c for c in FAULTS if c.name == "task=_base")
    work = Work(tmp_path, run_command)
    p = run_command(case.stage, work.args(case))
    assert classify(case, p, work)[0] == "clear error" and p.returncode == 2
    assert not (tmp_path / "runs").exists()               # refused before Hydra made the run folder


@pytest.mark.parametrize("module,bad", [("predictor.train", "predictor.train.lead_in.copies=-1"),
                                        ("data_pipeline", "preprocess.min_frames=1")])
def test_a_refused_stage_1_or_2_launch_leaves_its_run_folder_as_it_was(tmp_path, module, bad):
    """A refusal after Hydra wrote its record: a new folder is removed, an earlier launch's record put back."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    new = tmp_path / "new" / "run"   # two folders made for it: neither left
    p = subprocess.run([sys.executable, "-m", module, f"artifacts_dir={tmp_path / 'art'}", bad,
                        f"hydra.run.dir={new}"], cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "Traceback" not in p.stderr and bad.split("=")[0] in p.stderr
    assert not (tmp_path / "new").exists(), sorted(os.listdir(tmp_path / "new"))
    old = tmp_path / "old"
    (old / ".hydra").mkdir(parents=True)
    (old / ".hydra" / "config.yaml").write_text("an earlier launch's record\n")
    os.utime(old / ".hydra" / "config.yaml", ns=(10**18, 10**18))
    p = subprocess.run([sys.executable, "-m", module, f"artifacts_dir={tmp_path / 'art'}", bad,
                        f"hydra.run.dir={old}"], cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 2
    assert sorted(q.name for q in old.rglob("*")) == [".hydra", "config.yaml"]
    assert (old / ".hydra" / "config.yaml").read_text() == "an earlier launch's record\n"
    assert (old / ".hydra" / "config.yaml").stat().st_mtime_ns == 10**18


def test_far_guidance_robot_shape_rows_are_points_of_three_numbers():
    from trackrl_core.errors import ConfigError
    from trackrl_core.validation import validate

    validate(compose("predictor_train", ["predictor=tiny"]), ("predictor",))   # the default: five [x, y, z]
    for bad in ("[[0,0],[0,0],[0,0],[0,0],[0,0]]", "[[0,0,nan],[0,0,0],[0,0,0],[0,0,0],[0,0,0]]"):
        with pytest.raises(ConfigError, match="robot_shape.*x, y, z"):
            validate(compose("predictor_train", ["predictor=tiny", f"predictor.eval.guidance_far.robot_shape={bad}"]),
                     ("predictor",))


@pytest.mark.parametrize("bad,named", [("agent.logger=wandbb", "agent.logger='wandbb'"),
                                       ("render.world=4", "render.world=4")])
def test_values_rsl_rl_or_the_video_would_fail_on_late_are_refused_at_composition(bad, named):
    from trackrl_core.config_schema import STAGE3
    from trackrl_core.errors import ConfigError
    from trackrl_core.validation import validate

    validate(compose("run", ["scale=smoke", "render.world=3"]), STAGE3)   # world 3 of 4: fine
    with pytest.raises(ConfigError, match=named.replace(".", r"\.").replace("'", "'?")):
        validate(compose("run", ["scale=smoke", bad]), STAGE3)
