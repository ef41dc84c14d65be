"""The fault section of ``benchmarks/bad_inputs.py``: faults of a run, not of a value.

Two jobs in one run folder (a live lock, a stale one, a sweep relaunched into its folder), Ctrl-C
(once: checkpoint at the next iteration or epoch; twice: at once), a full disk (a small tmpfs where
the box lets us mount one, else ENOSPC injected where trackrl opens its temporary files), a
relaunch after a refused first launch, a quoted non-ASCII ``hydra.run.dir``, the commands outside
the schema (``trackrl.play``, ``trackrl.report``, ``trackrl.retarget``), a ``strict`` run after a
lenient build, internal config groups, an impossible ``num_envs``, killed writers' temp files.

The other job holding a folder is a real process that takes the lock (``HOLD``). ``expect="stopped"``:
exit status 130 (ended by SIGINT) with the case's ``names`` printed and its ``check`` holding.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from bad_input_cases import MODULES, Case, Work, garble, in_output, run_command

ROOT = Path(__file__).resolve().parents[1]
HOLD = ("import sys; from trackrl_core import run_lock; run_lock.acquire(sys.argv[1], log=lambda s: None); "
        "print('held', flush=True); sys.stdin.read()")
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}


def hold(work: Work, folder: Path, kill: bool = False) -> subprocess.Popen:
    """Another process holding ``folder``'s run lock (``kill``: SIGKILLed at once, its lock file left)."""
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], cwd=ROOT, env=ENV, stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    if kill:
        p.kill()
        p.wait()
    else:
        work.state.setdefault("holders", []).append(p)
    return p


def release_holders(work: Work) -> None:
    for p in work.state.pop("holders", []):
        p.kill()
        p.wait()


def _listing(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*")}


def _busy(work: Work) -> None:
    folder = work.copy_run("busy")
    work.state["pid"] = hold(work, folder).pid
    work.state["listing"] = _listing(folder)


def _nothing_written(work: Work) -> tuple[bool, str]:
    same = _listing(work.folder / "runs" / "busy") == work.state["listing"]
    release_holders(work)
    return same, "nothing written into the running job's folder" if same else "the refused launch wrote there"


def _interrupt(stage: str, args: list[str], marker: str, times: int, delay: float = 0.0):
    """Run a command, and once ``marker`` is printed send it ``times`` SIGINTs (50 ms apart)."""

    p = subprocess.Popen([sys.executable, "-m", MODULES[stage], *args], cwd=ROOT, env=ENV, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    out = []
    for line in p.stdout:
        out.append(line)
        if marker in line:
            time.sleep(delay)
            for i in range(times):
                p.send_signal(signal.SIGINT)
                time.sleep(0.05 if i + 1 < times else 0)
            break
    rest, _ = p.communicate(timeout=600)
    return subprocess.CompletedProcess(p.args, p.returncode, "".join(out) + rest, "")


def _sigint_run(times: int):
    def command(work: Work):
        folder = work.folder / "runs" / f"sigint{times}"
        work.state[f"sigint{times}"] = folder
        return _interrupt("run", work.common("run", "synthetic") + ["agent.max_iterations=200",
                          f"hydra.run.dir={folder}"], "Learning iteration 1/", times)
    return command


def _checkpoint_after_iteration_1(work: Work, p) -> tuple[bool, str]:
    folder = work.state["sigint1"]
    its = sorted(int(f.stem.split("_")[1]) for f in folder.glob("model_*.pt"))
    # the signal goes out once iteration 1's log line is printed, so iteration 1 is learnt: its
    # checkpoint (the stop caught at its end) or a later one (caught at the next) loses nothing
    ok = bool(its) and its[-1] >= 1 and not list(folder.rglob("*.tmp")) and not (folder / "run.mcap").exists()
    return ok, f"checkpoints {its}, no temp file" if ok else f"checkpoints {its}: the stop lost work"


def _stopped_at_once(work: Work, p) -> tuple[bool, str]:
    """The second Ctrl-C stopped the run at once (or came after the first had already stopped it at the
    end of its iteration: a checkpoint), and no temporary or lock file is left either way."""
    folder, out = work.state["sigint2"], p.stdout + p.stderr
    left = list(folder.rglob("*.tmp")) + list(folder.glob(".trackrl.lock"))
    how = "at once" if "stopped at once" in out else "after its iteration" if "checkpoint written" in out else None
    return how is not None and not left, f"stopped {how}, no temp or lock file left" if not left else f"left: {left}"


def _sigint_stage2(work: Work):
    art = work.folder / "art_sigint2"
    if not art.exists():
        shutil.copytree(work.art / "human_motion", art / "human_motion")
    work.state["sigint2"] = art
    args = [a for a in work.common("predictor", "synthetic", art) if not a.startswith("predictor.train.epochs")]
    args += ["predictor.train.epochs=500", f"hydra.run.dir={work.folder / 'hydra' / 'sigint2'}"]
    return _interrupt("predictor", args, "M params", 1, delay=1.0)   # a second into its first epoch


def _stage2_checkpoint(work: Work, p) -> tuple[bool, str]:
    ck = list(work.state["sigint2"].rglob("checkpoint.pt"))
    left = list(work.state["sigint2"].rglob("*.tmp"))
    return bool(ck) and not left, "checkpoint.pt written, no temp file" if ck and not left else f"{ck}, {left}"


def _small_disk(work: Work, name: str, size: str) -> Path | None:
    """A tmpfs of ``size`` (None where mounting is not allowed: ENOSPC is injected instead)."""
    folder = work.folder / name
    folder.mkdir(exist_ok=True)
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)], capture_output=True)
    if p.returncode != 0:
        return None
    work.state.setdefault("mounts", []).append(folder)
    return folder


INJECT = ("import errno, runpy, sys; import trackrl_core.atomic as a; real = a._open\n"
          "class Full:\n    def __init__(s, p, m): s.f = real(p, m)\n"
          "    def write(s, d): raise OSError(errno.ENOSPC, 'No space left on device')\n"
          "    def __getattr__(s, n): return getattr(s.f, n)\n"
          "    def __enter__(s): return s\n    def __exit__(s, *e): s.f.close()\n"
          "a._open = Full; sys.argv[0] = sys.argv[1]; del sys.argv[1]\n"
          "runpy.run_module(sys.argv[0], run_name='__main__')")


def _disk_full(stage: str, where: str, size: str):
    def command(work: Work):
    
        disk = _small_disk(work, f"disk_{stage}", size)
        target = disk or work.folder / f"disk_{stage}"
        work.state[f"disk_{stage}"] = target
        args = work.common(stage, "synthetic") + [f"{where}={target / 'x'}"]
        if stage != "run":
            args.append(f"hydra.run.dir={work.folder / 'hydra' / ('disk_' + stage)}")
        cmd = ["-m", MODULES[stage]] if disk else ["-c", INJECT, MODULES[stage]]
        return subprocess.run([sys.executable, *cmd, *args], cwd=ROOT, env=ENV, capture_output=True, text=True,
                              timeout=600)
    return command


def _disk_clean(stage: str):
    def after(work: Work) -> tuple[bool, str]:
        target = work.state[f"disk_{stage}"]
        left = [p for p in target.rglob("*") if ".tmp" in p.name]
        for m in work.state.pop("mounts", []):
            subprocess.run(["umount", str(m)], capture_output=True)
        return not left, "the partial file was removed" if not left else f"left: {left}"
    return after


def _refused_first(work: Work) -> None:

    folder = work.folder / "runs" / "refused_first"
    p = run_command("run", work.common("run", "synthetic") + ["num_envs=0", f"hydra.run.dir={folder}"])
    assert p.returncode == 2 and not folder.exists(), p.stderr[-1000:]


def _quoted(work: Work) -> Path:
    folder = work.folder / "runs" / "é ü" / "run"
    if not folder.exists():
        shutil.copytree(work.base_run, folder)
    return folder


def _no_stray_folder(work: Work) -> tuple[bool, str]:
    stray = [p.name for p in (*ROOT.iterdir(), *(work.folder / "runs").iterdir()) if p.name.startswith(("'", '"'))]
    return not stray, "no stray folder" if not stray else f"stray folders: {stray}"


def _lenient_build(work: Work) -> None:

    root = work.copy_dataset("lenient")
    next(root.glob("*-subject-*/*/meta.yml")).unlink()
    p = run_command("data", [f"artifacts_dir={work.folder / 'art_lenient'}", "source=dexycb", f"source.root={root}",
                             f"hydra.run.dir={work.folder / 'hydra' / 'lenient'}"])
    assert p.returncode == 0, p.stderr[-1000:]


def _stale_temps(work: Work) -> None:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    from trackrl_core.atomic import HOST

    folder = work.copy_run("stale_temps")
    (folder / f".model_2.pt.{HOST}.{dead.pid}.0123abcd.tmp").write_bytes(b"\0" * 100_000)


def _report(args):
    def command(work: Work):
        return subprocess.run([sys.executable, "-m", "trackrl.report", *args(work)], cwd=ROOT, env=ENV,
                              capture_output=True, text=True, timeout=300)
    return command


def _remember(name: str):
    """Setup: the copied run ``name`` (made now, before the case's arguments name it) and its listing."""
    def setup(w: Work) -> None:
        w.copy_run(name)
        w.state[name] = _listing(w.folder / "runs" / name)
    return setup


def _unchanged(name: str, listing=None):
    """After: run ``name``'s folder listed (``listing``, default :func:`_listing`) as its setup recorded it."""
    def after(w: Work) -> tuple[bool, str]:
        same = (listing or _listing)(w.folder / "runs" / name) == w.state[name]
        return same, "the run's folder as it was" if same else "the refused launch changed the run's folder"
    return after


def _gone(name: str):
    def after(w: Work) -> tuple[bool, str]:
        left = w.folder / "runs" / name
        return not left.exists(), "no folder left" if not left.exists() else f"left: {sorted(os.listdir(left))}"
    return after


def _saved_resume_false(w: Work) -> None:
    """A stopped run launched with resume=false: its saved overrides hold it."""
    import yaml

    folder = w.copy_run("saved_false")
    saved = folder / ".hydra" / "overrides.yaml"
    saved.write_text(yaml.safe_dump(yaml.safe_load(saved.read_text()) + ["resume=false"]))


def _env_artifacts(value):
    def command(w: Work):
        env = {**ENV, "TRACKRL_ARTIFACTS": value(w)}
        return subprocess.run([sys.executable, "-m", MODULES["data"], f"hydra.run.dir={w.folder / 'hydra' / 'env_art'}"],
                              cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    return command


def _report_linked(w: Work):
    sweep = w.folder / "linked_sweep"
    sweep.mkdir(exist_ok=True)
    if not (sweep / "0-run").exists():
        (sweep / "0-run").symlink_to(w.base_run, target_is_directory=True)
    return subprocess.run([sys.executable, "-m", "trackrl.report", str(sweep), "--out", str(w.folder / "rep_linked")],
                          cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)


R, P, D, F = "run", "predictor", "data", "fault"
FAULTS = [
    Case("second launch, job running", R, F, lambda w: [f"hydra.run.dir={w.folder / 'runs' / 'busy'}"],
         names=("in use", "a job still runs", "pid"), setup=_busy, after=_nothing_written, base="bare"),
    Case("stale lock of a killed job", R, F, lambda w: [f"hydra.run.dir={w.copy_run('stale_lock')}"],
         expect="handled", setup=lambda w: hold(w, w.copy_run("stale_lock"), kill=True),
         check=in_output("stale lock of pid", "taking it over", "resumed"), base="bare"),
    Case("sweep relaunched, job running", R, F, lambda w: ["-m", f"hydra.sweep.dir={w.folder / 'sweep'}", "seed=0,1"],
         names=("in use", "0-ours-seed0"), setup=lambda w: hold(w, w.folder / "sweep" / "0-ours-seed0"),
         after=lambda w: (release_holders(w), (True, ""))[1], base="bare"),
    Case("Ctrl-C stage 3", R, F, expect="stopped", command=_sigint_run(1),
         names=("SIGINT received", "checkpoint written"), check=_checkpoint_after_iteration_1),
    Case("Ctrl-C twice stage 3", R, F, expect="stopped", command=_sigint_run(2), check=_stopped_at_once),
    Case("Ctrl-C stage 2", P, F, expect="stopped", command=_sigint_stage2,
         names=("SIGINT received", "stopped after step"), check=_stage2_checkpoint),
    Case("disk full stage 1", D, F, names=("disk full writing", "human_motion.mcap", "free there"),
         command=_disk_full("data", "artifacts_dir", "64k"), after=_disk_clean("data")),
    Case("disk full stage 3", R, F, names=("disk full writing", "free there"),
         command=_disk_full("run", "hydra.run.dir", "256k"), after=_disk_clean("run")),
    Case("relaunch after a refused launch", R, F, lambda w: [f"hydra.run.dir={w.folder / 'runs' / 'refused_first'}"],
         expect="handled", setup=_refused_first, check=in_output("run artifact:")),
    Case("quoted non-ASCII run dir", R, F, lambda w: [f"hydra.run.dir='{_quoted(w)}'"], expect="handled",
         check=in_output("saved config is restored", "nothing to train"), after=_no_stray_folder, base="bare"),
    Case("stale temp file of a killed job", R, F, lambda w: [f"hydra.run.dir={w.folder / 'runs' / 'stale_temps'}"],
         expect="handled", setup=_stale_temps, check=in_output("removed 1 temporary file(s)"), base="bare"),
    Case("strict after a lenient build", D, F, lambda w: [f"artifacts_dir={w.folder / 'art_lenient'}", "source=dexycb",
                                                          f"source.root={w.folder / 'dex' / 'lenient'}", "strict=true"],
         names=("meta.yml: file missing",), setup=_lenient_build, base="dexycb"),
    Case("task=_base", R, F, ["task=_base"], names=("_base", "grasp_lift")),
    Case("num_envs too many", R, F, ["num_envs=100000000"], names=("num_envs=100000000", "free")),
    Case("play steps=abc", "play", F, lambda w: [f"run={w.base_run}", "steps=abc"], names=("steps", "abc"),
         base="bare"),
    Case("play corrupt checkpoint", "play", F, lambda w: [f"run={w.base_run}", f"checkpoint={w.folder / 'torn.pt'}"],
         setup=lambda w: garble(w.folder / "torn.pt"), names=("torn.pt", "not a loadable"), base="bare"),
    Case("play out= a file", "play", F, lambda w: [f"run={w.base_run}", f"out={w.folder / 'a_file'}"],
         names=("out=", "existing file"), base="bare"),
    Case("report --out a file", "report", F, command=_report(lambda w: [str(w.folder / "runs"), "--out",
                                                                         str(w.folder / "report.md")]),
         names=("--out", "existing file"), setup=lambda w: (w.folder / "report.md").write_text("a file")),
    Case("retarget ik.iterations=0", "retarget", F, lambda w: [f"artifacts_dir={w.art}", "ik.iterations=0"],
         names=("ik.iterations",), base="bare"),
    # issue 32: relaunch and refusal never lose work; every command's bad values are one line
    Case("resume=false into a run's folder", R, F, lambda w: [f"hydra.run.dir={w.copy_run('restart')}", "resume=false"],
         names=("resume=false", "mix two runs"), setup=_remember("restart"), after=_unchanged("restart"), base="bare"),
    Case("saved resume=false not restored", R, F, lambda w: [f"hydra.run.dir={w.folder / 'runs' / 'saved_false'}"],
         expect="handled", setup=_saved_resume_false, check=in_output("resumed"), base="bare"),
    Case("refused while the env is built", R, F, lambda w: [f"hydra.run.dir={w.folder / 'runs' / 'env_refused'}",
                                                           "reward=task", "num_envs=100000000"],
         names=("num_envs=100000000",), after=_gone("env_refused")),
    Case("+agent.max_iteration=3", R, F, ["+agent.max_iteration=3"], names=("max_iteration", "max_iterations")),
    Case("seed beyond 2^32-1", R, F, ["seed=4294967296"], names=("seed=4294967296", "4294967295")),
    Case("retarget device=cuda w/o CUDA", "retarget", F, lambda w: [f"artifacts_dir={w.art}", "device=cuda"],
         names=("device=cuda", "CUDA is not available"), base="bare"),   # (a CPU box: the case's premise)
    Case("retarget device=tpu", "retarget", F, lambda w: [f"artifacts_dir={w.art}", "device=tpu"],
         names=("device='tpu'",), base="bare"),
    Case("play seed beyond 2^32-1", "play", F, lambda w: [f"run={w.base_run}", "seed=4294967296"], names=("seed",),
         base="bare"),
    Case("TRACKRL_ARTIFACTS a file", D, F, command=_env_artifacts(lambda w: str(w.folder / "a_file")),
         names=("is a file", "TRACKRL_ARTIFACTS")),
    Case("TRACKRL_ARTIFACTS empty", D, F, command=_env_artifacts(lambda w: ""), names=("empty", "TRACKRL_ARTIFACTS")),
    Case("play all checkpoints unreadable", "play", F, lambda w: [f"run={w.copy_run('play_torn')}"],
         setup=lambda w: [garble(p) for p in w.copy_run("play_torn").glob("model_*.pt")],
         names=("checkpoint=", "none of its checkpoints loads"), check=None, base="bare"),
    Case("report on symlinked runs", "report", F, expect="handled", command=_report_linked,
         check=in_output("1 runs")),
]
