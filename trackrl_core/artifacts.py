"""Every trackrl artifact is one MCAP file, written and read by this module.

File layout (the same for every stage; each stage documents its own channels and attachments in
its module, next to the code that writes them, as ``SCHEMA`` text):

* metadata record ``trackrl`` (string map, values JSON-encoded):
    ``stage``           stage name, e.g. ``human_motion``, ``predictor``, ``run``
    ``schema_version``  integer; readers refuse other versions
    ``config``          the stage's resolved config (JSON object)
    ``upstream``        ``{artifact name: digest}`` (:attr:`Artifact.digest`) of the artifacts it was made from
    ``key``             the cache key the artifact is stored under (:func:`trackrl_core.cache.cache_key`)
    ``git_rev``         the project's git revision (``-dirty`` if the tree had changes)
    ``created``         ISO-8601 UTC creation time
* typed messages: JSON channels (``message_encoding=json``, ``schema_encoding=jsonschema``, each
  with the JSON Schema its writer declares) for data that people or scripts read, protobuf channels
  with Foxglove schemas for visualisation.
* log times are wall-clock nanoseconds since the Unix epoch and never decrease in file order: a
  message without an explicit time gets "now" (or just after the previous message); a replay
  (a rollout, a clip) is laid out from :meth:`ArtifactWriter.timeline` at its own rate, and what
  follows it comes after its end. :mod:`trackrl.mcap_check` checks all of this on any file.
* attachments for binary blobs: ``*.npz`` (``application/x-npz``, numpy ``savez``) for arrays,
  ``*.pt`` (``application/x-torch``, ``torch.save``) for weights.

Writes are atomic: a hidden temporary file in the target folder, fsynced, renamed over the target;
a writer killed midway leaves only the temporary file, which no reader opens (not ``*.mcap``).

Caching (a stage's artifact under its cache key, reused while valid) is :mod:`trackrl_core.cache`.
An artifact's digest is its content
digest (:mod:`trackrl_core.checksums`: no times in it, so an identical rebuild keeps it), recorded with a
checksum of the rest in a ``trackrl.content`` metadata record and verified on opening: a file
corrupted anywhere is an :class:`ArtifactError`, so a corrupted cache entry is rebuilt.
"""

from __future__ import annotations

import datetime as _dt
import io
import json
import os
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from trackrl_core import atomic, checksums
from trackrl_core.checksums import CONTENT_RECORD, IDENTITY_FIELDS, ContentHash, file_digest  # noqa: F401 (re-export)
from trackrl_core.errors import ArtifactError

_MAGIC = b"\x89MCAP0\r\n"
_LIBRARY = "trackrl"


@dataclass(frozen=True)
class ArtifactMeta:
    stage: str
    schema_version: int
    config: dict
    upstream: dict
    key: str
    git_rev: str
    created: str


def git_revision() -> str:
    """The project's git revision, ``unknown`` outside a checkout."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "--verify", "-q", "HEAD"], cwd=root,
                              capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    # before the first commit rev-parse fails (and without --verify would echo "HEAD")
    rev = head.stdout.strip() if head.returncode == 0 else ""
    return (rev or "unknown") + ("-dirty" if rev and dirty else "")


class ArtifactWriter:
    """Writes one artifact atomically. Use as a context manager: the file appears at ``path`` only
    when the ``with`` block ends without an exception."""

    def __init__(self, path: str | os.PathLike, *, stage: str, schema_version: int, config: dict,
                 upstream: dict | None = None, key: str = ""):
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = atomic.temp_path(self.path)   # atomic.sweep_stale knows its writer
        self._json_channels: dict[str, int] = {}
        self._proto_channels: dict[str, tuple[int, str]] = {}
        self._seq = self._last_ns = 0
        meta = {
            "stage": stage, "schema_version": int(schema_version), "config": config,
            "upstream": upstream or {}, "key": key, "git_rev": git_revision(),
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        }
        record = {k: json.dumps(v, default=str) for k, v in meta.items()}
        self._fh = atomic._open(self._tmp, "wb")
        with atomic.cleaned(self.path, self._tmp):   # a full disk already here: no temp file left
            self._w = Writer(self._fh, compression=CompressionType.ZSTD)
            self._w.start(profile="", library=_LIBRARY)
            self._w.add_metadata("trackrl", record)
        # the content digest (trackrl_core.checksums): git_rev and created are not part of what was made
        self._content = ContentHash({k: json.loads(record[k]) for k in IDENTITY_FIELDS})
        self.digest: str | None = None   # set by commit()
        self._done = False

    # -- messages -----------------------------------------------------------------------------
    def write(self, topic: str, obj: dict, *, schema: dict, log_time_ns: int | None = None,
              volatile: bool = False) -> None:
        """A JSON message on ``topic``; ``schema`` (the channel's JSON Schema) is registered with the
        channel's first message (later messages on the topic must fit the same schema). ``volatile``
        (given with the topic's first message): the topic carries timings, so it is checked but not
        part of the content digest (:mod:`trackrl_core.checksums`)."""
        if topic not in self._json_channels:
            self._declare(topic, volatile)
            if not schema.get("properties") and schema.get("type") == "object":
                raise ArtifactError(f"{self.path}: topic {topic}: a JSON channel needs a schema that "
                                    f"names its fields, not a bare {{'type': 'object'}}")
            sid = self._w.register_schema(name=topic.strip("/").replace("/", "."),
                                          encoding="jsonschema", data=json.dumps(schema).encode())
            self._json_channels[topic] = self._w.register_channel(topic=topic,
                                                                  message_encoding="json",
                                                                  schema_id=sid)
        self._add(topic, self._json_channels[topic], json.dumps(obj, default=_json_default).encode(),
                  log_time_ns)

    def write_proto(self, topic: str, message: Any, *, log_time_ns: int | None = None,
                    volatile: bool = False) -> None:
        """A protobuf message (e.g. ``foxglove.SceneUpdate``) on ``topic`` (``volatile``: see :meth:`write`;
        a Foxglove scene stamped with its log time is volatile)."""
        from mcap_protobuf.schema import register_schema

        name = type(message).DESCRIPTOR.full_name
        if topic not in self._proto_channels:
            self._declare(topic, volatile)
            sid = register_schema(self._w, type(message))
            cid = self._w.register_channel(topic=topic, message_encoding="protobuf", schema_id=sid)
            self._proto_channels[topic] = (cid, name)
        cid, registered = self._proto_channels[topic]
        if registered != name:
            raise ArtifactError(f"{self.path}: topic {topic} carries {registered}, not {name}")
        self._add(topic, cid, message.SerializeToString(), log_time_ns)

    def _declare(self, topic: str, volatile: bool) -> None:
        if volatile:
            self._content.volatile_topics.add(topic)

    def timeline(self) -> int:
        """The wall-clock time (ns) a replay written now starts at: now, or after the last message."""
        return max(time.time_ns(), self._last_ns)

    def _add(self, topic: str, channel_id: int, data: bytes, log_time_ns: int | None) -> None:
        if log_time_ns is None:  # now, strictly after what came before
            t = max(time.time_ns(), self._last_ns + 1)
        else:
            t = int(log_time_ns)
            if t < self._last_ns:
                raise ArtifactError(f"{self.path}: topic {topic}: log time {t} ns is before the previous "
                                    f"message's ({self._last_ns} ns); log times must not decrease")
        self._last_ns = t
        self._content.message(topic, data)
        self._w.add_message(channel_id=channel_id, log_time=t, publish_time=t, data=data,
                            sequence=self._seq)
        self._seq += 1

    # -- attachments --------------------------------------------------------------------------
    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        now = time.time_ns()
        self._content.attachment(name, media_type, data)
        self._w.add_attachment(create_time=now, log_time=now, name=name, media_type=media_type,
                               data=data)

    def attach_arrays(self, name: str, arrays: dict[str, np.ndarray]) -> None:
        buf = io.BytesIO()
        np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
        self.attach(name, buf.getvalue(), "application/x-npz")

    def attach_torch(self, name: str, obj: Any) -> None:
        import torch

        buf = io.BytesIO()
        torch.save(obj, buf)
        self.attach(name, buf.getvalue(), "application/x-torch")

    # -- commit / abort -----------------------------------------------------------------------
    def commit(self) -> Path:
        """Finish, fsync and rename; any failure (a full disk, Ctrl-C) removes the temporary file."""
        with atomic.cleaned(self.path, self._tmp):
            record = self._content.record()
            self._w.add_metadata(CONTENT_RECORD, record)
            self.digest = record["digest"]
            self._w.finish()
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            os.replace(self._tmp, self.path)
            atomic.fsync_dir(self.path.parent)   # make the rename itself durable
        self._done = True
        return self.path

    def abort(self) -> None:
        try:
            self._fh.close()       # flushes what is buffered: may fail again on a full disk
        except OSError:
            pass
        atomic.remove(self._tmp)
        self._done = True

    def __enter__(self) -> "ArtifactWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._done:
            return
        if exc_type is None:
            self.commit()
            return
        self.abort()
        err = atomic.write_error(self.path, exc)   # a full disk mid-write: one line, not a traceback
        if err is not None:
            raise err from None


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


class Artifact:
    """A validated, read-only view of an artifact file.

    Opening checks the MCAP framing (magic at both ends, readable summary) and the ``trackrl``
    metadata; ``stage``/``schema_version`` given here must match. Every failure is one
    :class:`ArtifactError` naming the file and what is wrong.
    """

    def __init__(self, path: str | os.PathLike, *, stage: str | None = None,
                 schema_version: int | None = None, verify: bool = True):
        self.path = Path(path)
        if self.path.is_dir():
            raise ArtifactError(f"{self.path}: is a folder, not an artifact (an .mcap file: give the file in it)")
        if not self.path.is_file():
            raise ArtifactError(f"{self.path}: artifact not found")
        size = self.path.stat().st_size
        with open(self.path, "rb") as f:
            head = f.read(len(_MAGIC))
            f.seek(max(0, size - len(_MAGIC)))
            tail = f.read(len(_MAGIC))
        if head != _MAGIC:
            raise ArtifactError(f"{self.path}: not an MCAP file (bad leading magic)")
        if tail != _MAGIC:
            raise ArtifactError(f"{self.path}: truncated or incomplete MCAP file "
                                f"(no closing magic; {size} bytes)")
        try:
            with open(self.path, "rb") as f:
                reader = self._reader(f)
                if reader.get_summary() is None:
                    raise ArtifactError(f"{self.path}: MCAP file has no summary section")
                raw = {m.name: m.metadata for m in reader.iter_metadata()}
                self._content = raw.get(CONTENT_RECORD)
                problem = None if self._content is None or not verify else checksums.verify(
                    self.path, {k: json.loads(raw["trackrl"][k]) for k in IDENTITY_FIELDS}, self._content,
                    self._reader)
        except ArtifactError:
            raise
        except Exception as e:  # mcap raises several exception types for corrupt files
            raise ArtifactError(f"{self.path}: corrupt MCAP file ({type(e).__name__}: {e})") from e
        if "trackrl" not in raw:
            raise ArtifactError(f"{self.path}: no 'trackrl' metadata record: not a trackrl artifact")
        if problem:
            raise ArtifactError(f"{self.path}: corrupt artifact: {problem} (the file changed after it was written)")
        try:
            m = {k: json.loads(v) for k, v in raw["trackrl"].items()}
            self.meta = ArtifactMeta(**{f: m[f] for f in ArtifactMeta.__dataclass_fields__})
        except (KeyError, ValueError, TypeError) as e:
            raise ArtifactError(f"{self.path}: malformed 'trackrl' metadata ({e})") from e
        if stage is not None and self.meta.stage != stage:
            raise ArtifactError(f"{self.path}: is a '{self.meta.stage}' artifact, expected '{stage}'")
        if schema_version is not None and self.meta.schema_version != schema_version:
            raise ArtifactError(f"{self.path}: schema version {self.meta.schema_version}, this "
                                f"trackrl reads version {schema_version} (re-run the stage)")
        self._digest: str | None = None

    @staticmethod
    def _reader(f):
        from mcap.reader import make_reader
        from mcap_protobuf.decoder import DecoderFactory

        return make_reader(f, decoder_factories=[DecoderFactory()])

    @property
    def digest(self) -> str:
        """The content digest (:mod:`trackrl_core.checksums`: equal for identical rebuilds); the file's
        sha256 for an artifact written before content digests existed."""
        if self._digest is None:
            self._digest = self._content["digest"] if self._content else file_digest(self.path)
        return self._digest

    def topics(self) -> dict[str, int]:
        """``{topic: message count}``."""
        with open(self.path, "rb") as f:
            s = self._reader(f).get_summary()
            counts = s.statistics.channel_message_counts if s.statistics else {}
            return {c.topic: counts.get(cid, 0) for cid, c in s.channels.items()}

    def messages(self, topic: str) -> Iterator[Any]:
        """Decoded messages on ``topic``: dicts for JSON channels, protobuf objects otherwise."""
        from mcap_protobuf.decoder import DecoderFactory

        decoders: dict[int, Callable[[bytes], Any]] = {}
        try:
            with open(self.path, "rb") as f:
                for schema, channel, message in self._reader(f).iter_messages(topics=[topic]):
                    if channel.message_encoding == "json":
                        yield json.loads(message.data)
                        continue
                    if channel.id not in decoders:
                        dec = DecoderFactory().decoder_for(channel.message_encoding, schema)
                        if dec is None:
                            raise ArtifactError(f"{self.path}: no decoder for topic {topic} "
                                                f"({channel.message_encoding})")
                        decoders[channel.id] = dec
                    yield decoders[channel.id](message.data)
        except ArtifactError:
            raise
        except Exception as e:
            raise ArtifactError(f"{self.path}: cannot read topic {topic} ({type(e).__name__}: {e})") from e

    def attachment(self, name: str) -> bytes:
        try:
            with open(self.path, "rb") as f:
                for a in self._reader(f).iter_attachments():
                    if a.name == name:
                        return a.data
        except Exception as e:
            raise ArtifactError(f"{self.path}: cannot read attachment {name} ({e})") from e
        raise ArtifactError(f"{self.path}: has no attachment '{name}'")

    def arrays(self, name: str) -> dict[str, np.ndarray]:
        try:
            with np.load(io.BytesIO(self.attachment(name)), allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except ArtifactError:
            raise
        except Exception as e:
            raise ArtifactError(f"{self.path}: attachment {name} is not a valid npz ({e})") from e

    def torch(self, name: str, map_location: str = "cpu") -> Any:
        import torch

        try:
            return torch.load(io.BytesIO(self.attachment(name)), map_location=map_location,
                              weights_only=True)
        except ArtifactError:
            raise
        except Exception as e:
            raise ArtifactError(f"{self.path}: attachment {name} is not a torch file ({e})") from e

