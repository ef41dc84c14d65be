"""What ``python -m trackrl.run`` does around Hydra: the run-folder lock, and a refused launch undone.

Hydra writes the run folder's ``.hydra/`` record and its log file before the job starts, so a job that
refuses its launch (a bad value, a relaunch of another config, a busy folder) has already written
into the folder. Left there, a *first* launch's record would make the corrected command a "relaunch"
of the refused config, refused again with the failed one's values. :func:`guard` (a folder typed as
``hydra.run.dir``) therefore

1. refuses a folder whose job still runs (:mod:`trackrl_core.run_lock`) before anything is created, and for
   a sweep (``-m``) a typed ``hydra.sweep.dir`` whose job folders are held the same way;
2. takes the folder's lock and restores a relaunch's saved config (:mod:`runners.relaunch`);
3. if the job does not accept the launch (:func:`accept`, called by :func:`runners.train.train` once
   it has checked everything), removes what this launch added to the folder — the folder too if it
   made it — and puts a relaunch's accepted record back.

Sweep jobs and folders Hydra names itself get step 3 from :func:`undo_refused` inside the job.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Iterator

from runners import resume
from runners.relaunch import override_key, override_value, restore_run_overrides
from trackrl_core import atomic, run_lock
from trackrl_core.errors import TrackrlError

_accepted: set[Path] = set()   # run folders whose launch the job accepted (its record kept)
FAILED = ".trackrl.failed"     # a sweep job's refusal, for the report (runners/report.py) and a relaunch
_sweep: dict = {"jobs": 0, "failed": []}   # this process's sweep jobs (Hydra's basic launcher: one by one)


def accept(run_dir: str | os.PathLike) -> None:
    _accepted.add(Path(run_dir).absolute())
    (Path(run_dir) / FAILED).unlink(missing_ok=True)   # an earlier refusal of this job, now put right


@contextlib.contextmanager
def sweep_job(run_dir: str | os.PathLike, multirun: bool) -> Iterator[None]:
    """A sweep job that refuses its launch: its one line printed, the refusal recorded in its folder
    (:data:`FAILED`), and the sweep goes on to its other jobs (Hydra would stop at the first one's
    exit); :func:`sweep_summary` says so at the end."""
    if not multirun:
        yield
        return
    _sweep["jobs"] += 1
    try:
        yield
    except TrackrlError as e:
        print(f"error: {e}", file=sys.stderr, flush=True)
        folder = Path(run_dir)
        fresh = folder.is_dir() and not resume.run_files(folder) and not (folder / resume.RECORD_KEPT).exists()
        if fresh and not isinstance(e, run_lock.RunFolderBusy):   # a folder of a run stays as it was
            atomic.write_text(folder / FAILED, json.dumps({"error": str(e)}) + "\n")
        _sweep["failed"].append((folder, str(e)))


def end_of_sweep() -> None:
    """After a sweep whose jobs failed: exit status 2, with each failed job named."""
    code = sweep_summary()
    if code:
        raise SystemExit(code)


def sweep_summary() -> int:
    """After a sweep: the exit status (2 if a job failed), each failed job named."""
    failed = _sweep["failed"]
    if not failed:
        return 0
    print(f"[trackrl] {len(failed)} of the sweep's {_sweep['jobs']} jobs failed (the others ran):", file=sys.stderr)
    for folder, error in failed:
        print(f"  {folder}: {error.splitlines()[0][:300]}", file=sys.stderr)
    return 2


def _typed(args: list[str], key: str) -> Path | None:
    found = [override_value(a) for a in args if "=" in a and override_key(a) == key]
    return Path(found[-1]).absolute() if found and found[-1] else None


def _writer() -> bool:
    return os.environ.get("RANK", "0") == "0"   # under torchrun rank 0 alone writes the run folder


def _refuse_busy_sweep(sweep: Path) -> None:
    """A sweep relaunched into its folder while one of its jobs still runs: refused before Hydra."""
    if not sweep.is_dir():
        return
    for job in sorted(p for p in sweep.iterdir() if p.is_dir()):
        info = run_lock.holder(job)
        if info is not None:
            raise run_lock.RunFolderBusy(f"hydra.sweep.dir={sweep}: its job folder {job.name} is in use by a "
                                         f"running job ({run_lock.describe(info)}); wait for it to end or "
                                         f"choose another hydra.sweep.dir. Nothing was written")


def undo_refused(run_dir: Path, busy: bool = False, added: set[str] = frozenset()) -> None:
    """Inside a job that refuses its launch: the accepted record back in ``.hydra/``, or — a first
    launch, no run in the folder — Hydra's record and log of this launch removed; ``added``: the names
    the refused work itself wrote there (removed). ``busy``: the folder is another job's; only its
    record is restored."""
    for name in added - {resume.RECORD, resume.RECORD_KEPT, run_lock.LOCK_NAME}:
        atomic.remove(run_dir / name)
    if (run_dir / resume.RECORD_KEPT).is_dir() or busy:
        resume.restore_record(run_dir)
        return
    if (run_dir / "run.mcap").exists() or any(run_dir.glob("model_*.pt")):
        return                                   # an older run's folder without a kept record: leave it
    shutil.rmtree(run_dir / resume.RECORD, ignore_errors=True)
    try:
        from hydra.core.hydra_config import HydraConfig

        log = run_dir / f"{HydraConfig.get().job.name}.log"
        log.unlink(missing_ok=True)
    except (ValueError, OSError):   # not under Hydra (a test calling train())
        pass


def _undo(run_dir: Path, existed: bool, before: set[str], since: float, logs: dict | None = None) -> None:
    """After a refused launch into a typed folder: what it added removed (the lock is already gone),
    the record Hydra rewrote since ``since`` replaced by the accepted one, and the run's log cut back
    to what it held (``logs``: name -> (size, mtime_ns); Hydra's logging appends the refused launch)."""
    if not run_dir.is_dir():
        return
    for name, (size, mtime) in (logs or {}).items():
        log = run_dir / name
        with contextlib.suppress(OSError):
            if log.is_file() and (log.stat().st_size, log.stat().st_mtime_ns) != (size, mtime):
                os.truncate(log, size)
                os.utime(log, ns=(mtime, mtime))
    for name in set(os.listdir(run_dir)) - before:
        atomic.remove(run_dir / name)
    record = run_dir / resume.RECORD / "config.yaml"
    if resume.RECORD in before and record.is_file() and record.stat().st_mtime >= since:
        resume.restore_record(run_dir)
    if not existed:
        with contextlib.suppress(OSError):
            run_dir.rmdir()       # only if empty: never anything this launch did not make


@contextlib.contextmanager
def guard(args: list[str]) -> Iterator[list[str]]:
    """The command-line arguments to hand to Hydra, with the typed run folder locked for the block
    (see the module docstring)."""
    from trackrl_core.stage import check_internal_choices, check_run_dir

    check_internal_choices(args, "run")
    if any(a.startswith("-") for a in args):     # multirun, Hydra's own flags: jobs lock their folders
        sweep = _typed(args, "hydra.sweep.dir")
        if sweep is not None and ("-m" in args or "--multirun" in args):
            _refuse_busy_sweep(sweep)
        yield args
        return
    run_dir = _typed(args, "hydra.run.dir")
    if run_dir is None or not _writer():
        yield restore_run_overrides(args)
        return
    busy = run_lock.holder(run_dir)
    if busy is not None:                         # before anything is created
        raise run_lock.refusal(run_dir, busy)
    existed, since = run_dir.is_dir(), time.time()
    before = set(os.listdir(run_dir)) if existed else set()
    logs = {p.name: (p.stat().st_size, p.stat().st_mtime_ns) for p in run_dir.glob("*.log")} if existed else {}
    dirs = {d: d.stat().st_mtime_ns for d in (run_dir, run_dir / resume.RECORD) if d.is_dir()}
    try:
        check_run_dir(args)
        with run_lock.hold(run_dir):
            yield restore_run_overrides(args)
    finally:
        if run_dir not in _accepted:
            _undo(run_dir, existed, before, since, logs)
            for d, mtime in dirs.items():   # the folders' own mtimes too: the folder exactly as it was
                with contextlib.suppress(OSError):
                    os.utime(d, ns=(mtime, mtime))
