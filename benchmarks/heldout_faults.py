"""The held-out faults of ``benchmarks/bad_inputs.py --heldout``: signals at other moments (SIGTERM,
SIGUSR1, SIGINT while the env is built, SIGKILL), relaunch sequences (stop, relaunch, change a value,
``resume=true/false/auto``), a multirun with a failing job and its report, read-only folders (a bind
mount: the box runs as root, so permissions alone would not stop a write), paths with spaces and the
``TRACKRL_ARTIFACTS`` variable. See :mod:`benchmarks.heldout_cases` for the bad values and files.
"""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from bad_input_cases import MODULES, Case, Work, in_output, run_command
from fault_cases import ENV, ROOT, _listing, _unchanged

R, P, D, G, L, M, O = "run", "predictor", "data", "signal", "relaunch", "multirun", "folder"


def _signal(stage: str, args, marker: str, sig: int, then=None):
    """Run a command; once ``marker`` is printed send ``sig``; ``then(work, first)``: a follow-up command."""
    def command(w: Work):
        p = subprocess.Popen([sys.executable, "-m", MODULES[stage], *args(w)], cwd=ROOT, env=ENV, text=True,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        out = []
        for line in p.stdout:
            out.append(line)
            if marker in line:
                p.send_signal(sig)
                break
        rest, _ = p.communicate(timeout=600)
        first = subprocess.CompletedProcess(p.args, p.returncode, "".join(out) + rest, "")
        return then(w, first) if then else first
    return command


def _run_args(name: str, *extra: str):
    return lambda w: w.common("run", "synthetic") + ["agent.max_iterations=6", *extra,
                                                     f"hydra.run.dir={w.folder / 'runs' / name}"]


def _models(folder: Path) -> list[int]:
    return sorted(int(f.stem.split("_")[1]) for f in folder.glob("model_*.pt"))


def _kept(name: str, at_least: int):
    def check(w: Work, p) -> tuple[bool, str]:
        folder = w.folder / "runs" / name
        its, left = _models(folder), list(folder.rglob("*.tmp")) + list(folder.glob(".trackrl.lock"))
        ok = bool(its) and its[-1] >= at_least and not left
        return ok, f"checkpoints {its}, no temp or lock file" if ok else f"checkpoints {its}, left {left}"
    return check


def _relaunch(name: str, *extra: str, expect_rc: int | None = None):
    """After the first command: relaunch into its folder the README's way (plus ``extra``)."""
    def then(w: Work, first):
        folder = w.folder / "runs" / name
        w.state[f"{name}_first"] = (first.returncode, _models(folder))
        w.state[name] = _files(folder)
        return run_command("run", [f"hydra.run.dir={folder}", *extra])
    return then


def _continued(name: str):
    def check(w: Work, p) -> tuple[bool, str]:
        rc, before = w.state[f"{name}_first"]
        after = _models(w.folder / "runs" / name)
        ok = rc in (143, 138) and before and after[-1] > before[-1] and "resumed" in p.stdout + p.stderr
        return ok, f"first exit {rc} at {before}, then resumed to {after[-1]}" if ok else f"{rc} {before} -> {after}"
    return check


def _files(folder: Path) -> dict:
    """Every file's mtime and every folder's name (a folder's own mtime moves when a record is put back)."""
    return {k: (v if not (folder / k).is_dir() else "dir") for k, v in _listing(folder).items()}


def _refused_unchanged(name: str):
    return _unchanged(name, _files)


def _sigkill_then_relaunch(w: Work):
    name = "killed"
    first = _signal("run", _run_args(name), "Learning iteration 2/", signal.SIGKILL)(w)
    time.sleep(0.5)
    folder = w.folder / "runs" / name
    w.state["killed_before"] = _models(folder)
    p = run_command("run", [f"hydra.run.dir={folder}"])
    return subprocess.CompletedProcess(p.args, p.returncode, first.stdout + p.stdout, p.stderr)


def _killed_resumed(w: Work, p) -> tuple[bool, str]:
    before, after = w.state["killed_before"], _models(w.folder / "runs" / "killed")
    out = p.stdout + p.stderr
    ok = bool(before) and "resumed" in out and after[-1] == 5 and (w.folder / "runs" / "killed" / "run.mcap").exists()
    return ok, f"killed at {before}, relaunch resumed and finished at {after[-1]}" if ok else f"{before} -> {after}"


def _no_hydra(w: Work) -> None:
    folder = w.copy_run("no_hydra")
    shutil.rmtree(folder / ".hydra", ignore_errors=True)
    shutil.rmtree(folder / ".hydra.accepted", ignore_errors=True)
    w.state["no_hydra_model0"] = (folder / "model_0.pt").stat().st_mtime_ns


def _model0_kept(w: Work, p) -> tuple[bool, str]:
    ok = (w.folder / "runs" / "no_hydra" / "model_0.pt").stat().st_mtime_ns == w.state["no_hydra_model0"]
    return ok, "model_0.pt kept" if ok else "model_0.pt overwritten: two runs in one folder"


def _user_file(w: Work) -> None:
    folder = w.folder / "runs" / "with_notes"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "notes.txt").write_text("my notes\n")


def _notes_kept(w: Work, p) -> tuple[bool, str]:
    folder = w.folder / "runs" / "with_notes"
    ok = (folder / "notes.txt").read_text() == "my notes\n" and (folder / "run.mcap").exists()
    return ok, "trained, notes.txt kept" if ok else "notes.txt lost or no run.mcap"


def _sweep(name: str, values: str):
    def command(w: Work):
        sweep = w.folder / name
        return run_command("run", ["-m", *w.common("run", "synthetic"), f"hydra.sweep.dir={sweep}", values])
    return command


def _sweep_report(w: Work):
    return subprocess.run([sys.executable, "-m", "trackrl.report", str(w.folder / "sweep_fail"), "--out",
                           str(w.folder / "rep_fail")], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)


def _read_only(folder: Path, w: Work) -> Path:
    subprocess.run(["mount", "--bind", str(folder), str(folder)], check=True)
    subprocess.run(["mount", "-o", "remount,ro,bind", str(folder)], check=True)
    w.state.setdefault("mounts", []).append(folder)
    return folder


def _unmount(w: Work) -> tuple[bool, str]:
    for m in w.state.pop("mounts", []):
        subprocess.run(["umount", str(m)], capture_output=True)
    return True, ""


def _ro_art_stage1_only(w: Work) -> Path:
    art = w.folder / "art_ro1"
    if not art.exists():
        shutil.copytree(w.art / "human_motion", art / "human_motion")
    return _read_only(art, w)


def _ro_art_full(w: Work) -> Path:
    return _read_only(w.copy_art("ro_full"), w)


def _spaced(w: Work) -> list[str]:
    art = w.folder / "art with space"
    if not art.exists():
        shutil.copytree(w.art, art)
    return [f"artifacts_dir={art}", f"hydra.run.dir={w.folder / 'runs' / 'a run with spaces'}"]


def _spaced_ok(w: Work, p) -> tuple[bool, str]:
    ok = (w.folder / "runs" / "a run with spaces" / "run.mcap").exists() and "cache hit: predictor" in p.stdout
    stray = [q.name for q in ROOT.iterdir() if q.name.startswith(("a run", "art with"))]
    return ok and not stray, "trained from the cache, no stray folder" if ok and not stray else f"{ok}, {stray}"


def _env_art(value, *args: str):
    def command(w: Work):
        v = value(w)
        return subprocess.run([sys.executable, "-m", MODULES["data"], *args,
                               f"hydra.run.dir={w.folder / 'hydra' / 'env_art2'}"], cwd=ROOT,
                              env={**ENV, "TRACKRL_ARTIFACTS": str(v)}, capture_output=True, text=True, timeout=300)
    return command


def _env_ro(w: Work) -> Path:
    folder = w.folder / "env_ro"
    folder.mkdir(exist_ok=True)
    return _read_only(folder, w)


HELDOUT_FAULTS = [
    # signals at other moments
    Case("SIGTERM stage 3", R, G, expect="stopped", status=143, command=_signal("run", _run_args("term3"),
         "Learning iteration 1/", signal.SIGTERM), names=("SIGTERM",), check=_kept("term3", 1)),
    Case("SIGUSR1 stage 3, relaunch", R, G, expect="handled",
         command=_signal("run", _run_args("usr1"), "Learning iteration 1/", signal.SIGUSR1,
                         then=_relaunch("usr1")),
         check=_continued("usr1")),
    Case("SIGINT while the env is built", R, G, expect="stopped", command=_signal("run", _run_args("int_build"),
         "Warp ", signal.SIGINT), names=("SIGINT received", "stopped after iteration 0"),   # the next clean point
         check=lambda w, p: (_models(w.folder / "runs" / "int_build") == [0] and
                             not list((w.folder / "runs").glob("int_build/*.tmp")), "model_0.pt, no temp file")),
    Case("SIGTERM stage 2", P, G, expect="stopped", status=143,
         command=_signal("predictor", lambda w: [a for a in w.common("predictor", "synthetic", w.folder / "art_term2")
                                                 if "epochs" not in a] + ["predictor.train.epochs=500",
                                                 f"hydra.run.dir={w.folder / 'hydra' / 'term2'}"], "M params",
                         signal.SIGTERM),
         setup=lambda w: shutil.copytree(w.art / "human_motion", w.folder / "art_term2" / "human_motion",
                                         dirs_exist_ok=True),
         names=("SIGTERM",), check=lambda w, p: (bool(list((w.folder / "art_term2").rglob("checkpoint.pt"))) and
                                                 not list((w.folder / "art_term2").rglob("*.tmp")), "checkpoint.pt")),
    Case("SIGKILL, then relaunch", R, G, expect="handled", command=_sigkill_then_relaunch, check=_killed_resumed),
    # relaunch sequences
    Case("stop, relaunch with seed=5", R, L, names=("seed",),
         command=_signal("run", _run_args("reseed"), "Learning iteration 1/", signal.SIGTERM,
                         then=_relaunch("reseed", "seed=5")), after=_refused_unchanged("reseed")),
    Case("stop, relaunch resume=false", R, L, names=("resume=false",),
         command=_signal("run", _run_args("rfalse"), "Learning iteration 1/", signal.SIGTERM,
                         then=_relaunch("rfalse", "resume=false")), after=_refused_unchanged("rfalse")),
    Case("stop, relaunch resume=true reward=dense", R, L, names=("reward",),
         command=_signal("run", _run_args("rtrue"), "Learning iteration 1/", signal.SIGTERM,
                         then=_relaunch("rtrue", "resume=true", "reward=dense")), after=_refused_unchanged("rtrue")),
    Case("finished run, resume=false", R, L, lambda w: [f"hydra.run.dir={w.copy_run('fin_false', finished=True)}",
                                                         "resume=false"],
         names=("resume=false",), setup=lambda w: w.state.__setitem__("fin_false", _files(
             w.copy_run("fin_false", finished=True))), after=_refused_unchanged("fin_false"), base="bare"),
    Case("finished run, eval.steps=5", R, L, lambda w: [f"hydra.run.dir={w.copy_run('fin_eval', finished=True)}",
                                                         "eval.steps=5"],
         expect="either", names=("eval.steps",), check=in_output("eval.steps"),
         setup=lambda w: w.state.__setitem__("fin_eval", _files(w.copy_run("fin_eval", finished=True))),
         after=_refused_unchanged("fin_eval"), base="bare"),
    Case("checkpoints, no .hydra, resume=true", R, L, lambda w: [f"hydra.run.dir={w.folder / 'runs' / 'no_hydra'}",
                                                                 "resume=true"],
         expect="either", names=("model_",), setup=_no_hydra, check=_model0_kept),
    Case("fresh launch beside a user file", R, L, lambda w: [f"hydra.run.dir={w.folder / 'runs' / 'with_notes'}"],
         expect="handled", setup=_user_file, check=_notes_kept),
    # multirun
    Case("multirun, second job refused", R, M, command=_sweep("sweep_fail", "num_envs=4,100000000"),
         names=("1 of the sweep's 2 jobs failed", "num_envs=100000000")),
    Case("report lists the refused job", "report", M, expect="handled", command=_sweep_report,
         check=in_output("FAILED", "refused")),
    Case("multirun, a bad value in the list", R, M, command=_sweep("sweep_abc", "seed=0,abc"), names=("seed", "abc")),
    # read-only folders, spaces, env vars
    Case("read-only cache, stage 2 missing", R, O, lambda w: [f"artifacts_dir={_ro_art_stage1_only(w)}"],
         names=("art_ro1",), after=_unmount),
    Case("read-only complete cache", R, O, lambda w: [f"artifacts_dir={_ro_art_full(w)}"], expect="handled",
         check=in_output("cache hit: predictor"), after=_unmount),
    Case("read-only stopped run", R, O, lambda w: [f"hydra.run.dir={_read_only(w.copy_run('ro_run'), w)}"],
         names=("ro_run",), after=_unmount, base="bare"),
    Case("spaces in artifacts_dir and run dir", R, O, _spaced, expect="handled", check=_spaced_ok),
    Case("TRACKRL_ARTIFACTS read-only", D, O, setup=_env_ro,   # the read-only folder made before the listing
         command=_env_art(lambda w: w.folder / "env_ro", "source.generator.num_sequences=8"),
         names=("TRACKRL_ARTIFACTS", "env_ro"), after=_unmount),
    Case("TRACKRL_ARTIFACTS new nested folder", D, O, expect="handled",
         command=_env_art(lambda w: w.folder / "env art" / "deep" / "er", "source.generator.num_sequences=8"),
         check=lambda w, p: (bool(list((w.folder / "env art").rglob("human_motion.mcap"))), "built there")),
]
