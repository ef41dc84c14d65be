"""Content checksums of an artifact: what makes two builds "the same artifact", and what proves a
file on disk is still the one that was written.

An MCAP file's bytes change on every build (log times, the ``created`` time, the git revision, the
zip timestamps inside ``np.savez``), so hashing the file would give every rebuild a new digest and
force every later stage to recompute. :class:`ContentHash` instead hashes, in write order:

* ``digest``   the stage, schema version, config, upstream digests and key; every message of the
  topics that are not *volatile* (topic + payload); every attachment (name, media type and, for
  npz, the arrays' names, dtypes, shapes and bytes rather than the zip bytes). Same inputs and
  config -> same digest; this is :attr:`trackrl_core.artifacts.Artifact.digest`, what cache keys use.
* ``volatile`` the messages of volatile topics: those that carry wall-clock times or durations
  (timing summaries, Foxglove scenes stamped with log times). Not part of the identity, but
  checked like the rest, so a file corrupted anywhere fails verification.

The writer records both in a ``trackrl.content`` metadata record; :func:`verify` recomputes them
from the file's contents on load.
"""

from __future__ import annotations

import hashlib
import io
import json

import numpy as np

CONTENT_RECORD = "trackrl.content"
IDENTITY_FIELDS = ("stage", "schema_version", "config", "upstream", "key")
NPZ = "application/x-npz"


def file_digest(path) -> str:
    """The sha256 of a file's bytes (a checkpoint's identity; an artifact's before content digests)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def canonical_npz(data: bytes) -> bytes:
    """The arrays of an npz blob as bytes that do not depend on when the zip was written."""
    out = hashlib.sha256()
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        for name in sorted(z.files):
            a = np.ascontiguousarray(z[name])
            out.update(json.dumps([name, a.dtype.str, list(a.shape)]).encode())
            out.update(a.tobytes())
    return out.digest()


class ContentHash:
    """The two running hashes of the module docstring; feed it in write (file) order."""

    def __init__(self, identity: dict):
        self._digest = hashlib.sha256(json.dumps({k: identity[k] for k in IDENTITY_FIELDS},
                                                 sort_keys=True, default=str).encode())
        self._attachments = hashlib.sha256()   # apart: the reader sees attachments apart from messages
        self._volatile = hashlib.sha256()
        self.volatile_topics: set[str] = set()

    def message(self, topic: str, data: bytes) -> None:
        h = self._volatile if topic in self.volatile_topics else self._digest
        h.update(b"m" + topic.encode() + b"\0" + len(data).to_bytes(8, "little"))
        h.update(data)

    def attachment(self, name: str, media_type: str, data: bytes) -> None:
        body = canonical_npz(data) if media_type == NPZ else data
        self._attachments.update(b"a" + name.encode() + b"\0" + media_type.encode() + b"\0"
                                 + len(body).to_bytes(8, "little"))
        self._attachments.update(body)

    def record(self) -> dict[str, str]:
        digest = hashlib.sha256(self._digest.digest() + self._attachments.digest()).hexdigest()
        return {"digest": digest, "volatile": self._volatile.hexdigest(),
                "volatile_topics": json.dumps(sorted(self.volatile_topics))}


def verify(path, identity: dict, recorded: dict, reader_factory) -> str | None:
    """None if the file's contents hash to ``recorded`` (its ``trackrl.content`` record), else what
    differs. ``reader_factory(f)`` opens an mcap reader on the file object."""
    h = ContentHash(identity)
    h.volatile_topics = set(json.loads(recorded.get("volatile_topics", "[]")))
    with open(path, "rb") as f:
        reader = reader_factory(f)
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            h.message(channel.topic, message.data)
    with open(path, "rb") as f:
        for a in reader_factory(f).iter_attachments():
            h.attachment(a.name, a.media_type, a.data)
    got = h.record()
    bad = [k for k in ("digest", "volatile") if got[k] != recorded.get(k)]
    return None if not bad else f"content checksum mismatch ({', '.join(bad)})"
