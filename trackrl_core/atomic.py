"""Every file trackrl writes goes through a temporary name and a rename: nothing half-written, ever.

* The temporary name is ``.<name>.<host>.<pid>.<random>.tmp[<suffix>]`` next to the target: hidden, not
  matched by any reader's pattern (``*.mcap``, ``model_*.pt``), and it names its writer, so
  :func:`sweep_stale` can tell the leftovers of a dead writer (a SIGKILL, a power cut) from the file
  of one still writing. ``<host>`` is a short hash of the host name: on a folder shared by several
  hosts a pid says nothing about another host's processes, and their files are left alone.
* Any exception inside the write — Ctrl-C (``KeyboardInterrupt``) and a failing rename included —
  removes the temporary file before it propagates (:func:`cleaned`), so a full disk stays no fuller.
* A full disk (``ENOSPC``, or a quota: ``EDQUOT``) is one :class:`~trackrl_core.errors.TrackrlError` line
  naming the file and the free space left (:func:`write_error`) instead of a traceback; torch's own
  zip writer turns it into "unexpected pos", so checkpoints are serialised in memory first and written
  here as bytes.

``_open`` is the one ``open`` of the temporary files: the tests replace it to inject a full disk.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import socket
import uuid
import zlib
from pathlib import Path
from typing import Callable, Iterator

from trackrl_core.errors import TrackrlError

HOST = f"{zlib.crc32(socket.gethostname().encode()):08x}"[:6]
# this module's names, and the ones older trackrl wrote (".<name>.<pid>.tmp", "<name>.<pid>.tmp")
_TEMP = re.compile(r"^\..+\.(?P<host>[0-9a-f]{6})\.(?P<pid>\d+)\.[0-9a-f]{8}\.tmp(\.\w+)?$")
_OLD_TEMP = re.compile(r"^.+\.(?P<pid>\d+)\.tmp$")
_open = open


def temp_path(path: str | os.PathLike, suffix: str = "") -> Path:
    """The temporary name of a write of ``path`` by this process (``suffix``: e.g. ``.mp4`` for a
    writer that picks the format by extension)."""
    path = Path(path)
    return path.with_name(f".{path.name}.{HOST}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{suffix}")


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:   # someone else's process: alive
        return True
    return True


def readable_size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"


def free_space(path: str | os.PathLike) -> str:
    """The free space of the file system holding ``path`` (its nearest existing parent), readable."""
    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return readable_size(shutil.disk_usage(p).free)
    except OSError:
        return "unknown"


def write_error(path: str | os.PathLike, e: BaseException) -> TrackrlError | None:
    """The one-line error of a failed write of ``path`` if the disk (or quota) is full, else None."""
    if isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT):
        return TrackrlError(f"disk full writing {path} ({e.strerror or 'no space left'}): {free_space(path)} "
                            f"free there; the partial file was removed, free some space and run again")
    return None


def remove(path: Path) -> None:
    """Remove a temporary file or folder if it is there (never raises: this runs while failing)."""
    try:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
    except OSError:
        pass


@contextlib.contextmanager
def cleaned(path: str | os.PathLike, *temps: Path) -> Iterator[None]:
    """Remove ``temps`` if the block raises anything (a signal included); a full disk is one line."""
    try:
        yield
    except BaseException as e:
        for t in temps:
            remove(Path(t))
        err = write_error(path, e)
        if err is not None:
            raise err from None
        raise


def fsync_dir(folder: str | os.PathLike) -> None:
    """Make a rename in ``folder`` durable (where the file system allows it)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:
        pass


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """A temporary path for a writer that wants a file name (onnx, av, matplotlib, a folder);
    renamed over ``path`` when the block ends without an exception, removed otherwise."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path, suffix)
    with cleaned(path, tmp):
        yield tmp
        os.replace(tmp, path)
        fsync_dir(path.parent)


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, before_rename: Callable[[], None] | None = None) -> Iterator:
    """The open (binary) temporary file of ``path``: fsynced and renamed over ``path`` after the block
    (``before_rename`` runs just before, e.g. to keep the file it replaces)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path)
    with cleaned(path, tmp):
        with _open(tmp, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())   # the data is on disk before the rename makes it the file
        if before_rename is not None:
            before_rename()
        os.replace(tmp, path)
        fsync_dir(path.parent)


def write_bytes(path: str | os.PathLike, data: bytes, before_rename: Callable[[], None] | None = None) -> Path:
    with atomic_file(path, before_rename) as f:
        f.write(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    return write_bytes(path, text.encode())


def torch_bytes(obj) -> bytes:
    """``torch.save`` into memory (a full disk is then an OSError of our write, not torch's "unexpected pos")."""
    import io

    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def stale_temps(folder: str | os.PathLike) -> list[Path]:
    """The temporary files (and folders) in ``folder`` whose writer, a process of this host, is gone."""
    found = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return []
    for p in entries:
        m = _TEMP.match(p.name)
        if m is not None:
            if m["host"] == HOST and not pid_alive(int(m["pid"])):
                found.append(p)
        elif (old := _OLD_TEMP.match(p.name)) is not None and not pid_alive(int(old["pid"])):
            found.append(p)
    return found


def prepare_folder(folder: str | os.PathLike, what: str, log=print) -> None:
    """Before ``what`` is written into ``folder``: a read-only place is one line (a read-only cache
    serves its hits; only a miss needs to write), and the temporary files of dead writers go."""
    p = Path(folder).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    if not os.access(p, os.W_OK | os.X_OK):
        env = os.environ.get("TRACKRL_ARTIFACTS")   # artifacts_dir's default (conf/paths/default.yaml)
        where = f" (artifacts_dir set by the environment variable TRACKRL_ARTIFACTS={env!r})" \
            if env and (p == Path(env).absolute() or Path(env).absolute() in p.parents) else ""
        raise TrackrlError(f"{what} is not in the cache and must be built, but {p} is read-only{where}; make it "
                           f"writable or give artifacts_dir=<a writable folder>")
    sweep_stale(folder, log)


def sweep_stale(folder: str | os.PathLike, log=print) -> list[Path]:
    """Remove :func:`stale_temps` of ``folder`` (a stage does this at its start), naming them."""
    stale = stale_temps(folder)
    for p in stale:
        remove(p)
    if stale:
        log(f"[trackrl] removed {len(stale)} temporary file(s) of interrupted writers in {folder}: "
            f"{', '.join(p.name for p in stale[:4])}{' ...' if len(stale) > 4 else ''}")
    return stale


def save_figure(fig, path: str | os.PathLike, dpi: int = 100) -> Path:
    """``fig.savefig`` through a temporary name (with the target's extension: matplotlib's format)."""
    with atomic_path(path, suffix=Path(path).suffix) as tmp:
        fig.savefig(tmp, dpi=dpi)
    return Path(path)
