"""The run-folder lock: one job at a time writes a run folder (``python -m trackrl.run``, sweep jobs too).

Two launches into one folder (a sweep relaunched while the first still runs, the same
``hydra.run.dir`` typed twice) would both resume the same checkpoint and overwrite each other's
checkpoints and ``run.mcap``. So a job holds ``<run folder>/.trackrl.lock`` while it runs: an
``fcntl.flock`` lock on the file, whose content names the holder (pid, host, start time, command).

* The kernel drops a flock when its process dies, however it dies (SIGKILL after a scheduler's grace
  time, the OOM killer, a lost node: NFS's lock manager does the same across hosts). A lock file whose
  lock is free is therefore stale: its former holder is named in a warning and the file is taken over,
  so a requeued job carries on without anyone removing it.
* A launch that finds the lock taken is refused with one line naming the running process
  (:class:`RunFolderBusy`), before it writes anything into the folder.
* The job removes its lock file when it ends (finished, refused, stopped by a signal).

Locks are re-entrant within a process (``trackrl.run`` takes the typed folder's lock before Hydra
writes into it, and :func:`runners.train.train` takes its run folder's, the same one). On a file
system without flock the holder's pid is checked instead (on this host; another host's is trusted).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import json
import os
import socket
import sys
from pathlib import Path
from typing import Iterator

from trackrl_core.atomic import pid_alive
from trackrl_core.errors import ConfigError

LOCK_NAME = ".trackrl.lock"
_held: dict[Path, int] = {}     # run folder -> the open, locked lock file of this process


class RunFolderBusy(ConfigError):
    """The run folder is locked by a job that still runs."""


def describe(info: dict | None) -> str:
    if not info:
        return "a process that did not say which (empty lock file)"
    cmd = info.get("command") or ""
    cmd = cmd if len(cmd) <= 60 else cmd[:57] + "..."
    return f"pid {info.get('pid')} on {info.get('host')} (since {info.get('started')}: {cmd})"


def _read(fd: int) -> dict | None:
    try:
        data = os.pread(fd, 65536, 0)
        info = json.loads(data.decode()) if data.strip() else None
        return info if isinstance(info, dict) else None
    except (OSError, ValueError):
        return None


def _flock(fd: int, op: int) -> bool | None:
    """True: locked; False: held by another process; None: this file system has no flock."""
    try:
        fcntl.flock(fd, op | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
    except OSError as e:
        if e.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
            return None
        raise


def _alive(info: dict | None) -> bool:
    """Without flock: whether the holder a lock file names still runs (another host's: assumed so)."""
    if not info or info.get("pid") == os.getpid() and info.get("host") == socket.gethostname():
        return False
    if info.get("host") != socket.gethostname():
        return True
    return pid_alive(int(info.get("pid", 0)))


def holder(run_dir: str | os.PathLike) -> dict | None:
    """Who holds ``run_dir``'s lock (a dict: pid, host, started, command), None if nobody does.
    Reads only: it creates nothing."""
    try:
        fd = os.open(Path(run_dir) / LOCK_NAME, os.O_RDONLY)
    except OSError:
        return None
    try:
        got = _flock(fd, fcntl.LOCK_SH)
        if got:
            fcntl.flock(fd, fcntl.LOCK_UN)
            return None
        info = _read(fd)
        return (info or {}) if got is False or _alive(info) else None
    finally:
        os.close(fd)


def refusal(run_dir: Path, info: dict | None) -> RunFolderBusy:
    pid = (info or {}).get("pid", "<pid>")
    return RunFolderBusy(f"{run_dir} is in use: a job still runs there ({describe(info)}); wait for it to end, "
                         f"stop it (kill -TERM {pid}: it checkpoints first) or choose another hydra.run.dir. "
                         f"Nothing was written")


def acquire(run_dir: str | os.PathLike, log=print) -> bool:
    """Lock ``run_dir`` (made if missing) for this process; True if newly locked, False if this process
    already held it. Raises :class:`RunFolderBusy` if a running job holds it."""
    run_dir = Path(run_dir).absolute()
    if run_dir in _held:
        return False
    busy = holder(run_dir)                    # refuse before creating anything
    if busy is not None:
        raise refusal(run_dir, busy)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / LOCK_NAME
    for _ in range(10):
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        got = _flock(fd, fcntl.LOCK_EX)
        old = _read(fd)
        if got is False or (got is None and _alive(old)):
            os.close(fd)
            raise refusal(run_dir, old)
        try:   # the holder may have removed the file between our open and our lock: lock the new one
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if not same:
            os.close(fd)
            continue
        if old:
            log(f"[trackrl] warning: {path}: stale lock of {describe(old)}, which is no longer running; "
                f"taking it over")
        me = {"pid": os.getpid(), "host": socket.gethostname(),
              "started": _dt.datetime.now().isoformat(timespec="seconds"), "command": " ".join(sys.argv)}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(me).encode(), 0)
        _held[run_dir] = fd
        return True
    raise RunFolderBusy(f"{path}: could not take the lock (the file keeps being replaced)")


def release(run_dir: str | os.PathLike) -> None:
    """Remove this process's lock file of ``run_dir`` (unlinked while still locked: no one else's)."""
    run_dir = Path(run_dir).absolute()
    fd = _held.pop(run_dir, None)
    if fd is None:
        return
    with contextlib.suppress(OSError):
        (run_dir / LOCK_NAME).unlink()
    os.close(fd)


def held(run_dir: str | os.PathLike) -> bool:
    return Path(run_dir).absolute() in _held


@contextlib.contextmanager
def hold(run_dir: str | os.PathLike, enabled: bool = True, log=print) -> Iterator[None]:
    """Hold ``run_dir``'s lock for the block (released at its end if this block took it)."""
    new = acquire(run_dir, log) if enabled else False
    try:
        yield
    finally:
        if new:
            release(run_dir)
