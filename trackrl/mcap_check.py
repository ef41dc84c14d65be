"""A structural check of any MCAP file trackrl writes (every stage's artifact, play.mcap).

    python -m trackrl.mcap_check FILE.mcap [FILE.mcap ...]      # one line per file; exit 1 on a problem
    check_mcap(path) -> dict                                   # raises ArtifactError listing problems

What it checks, beyond :class:`trackrl_core.artifacts.Artifact`'s framing and metadata:

* the file reads end to end with CRCs validated;
* every channel has a schema: JSON channels a JSON Schema that names its fields, and every message
  validates against it (draft 2020-12); protobuf channels a descriptor that decodes every message;
* log times are wall-clock (after 2020, not in the far future), never decrease in file order and
  strictly increase on each channel;
* Foxglove messages carry the log time as their own timestamp (scene entities, transforms, clouds);
* the channels and attachments the file's stage declares in ``EXPECTED`` are present, and every
  ``.npz`` attachment loads.
"""

from __future__ import annotations

import io
import json
import sys
import time
from pathlib import Path

import numpy as np

from trackrl_core.artifacts import Artifact
from trackrl_core.errors import ArtifactError

EARLIEST_NS = 1_577_836_800 * 10**9          # 2020-01-01: log times before it are not wall-clock
FUTURE_SLACK_NS = 7 * 24 * 3600 * 10**9      # a replay may run ahead of the clock, not by a week
# stage -> (channels, attachments) its writer always produces (optional ones are not listed)
EXPECTED = {
    "human_motion": ({"/sequences", "/summary"}, {"motion.npz", "objects.npz"}),
    "predictor": ({"/predictor/model_config", "/predictor/metrics", "/predictor/train_log"},
                  {"model.pt", "normalization.npz"}),
    "retargeted": ({"/sequences", "/summary"}, {"demos.npz", "objects.npz"}),
    "run": ({"/train/iteration", "/run/summary"}, {"actor.pt"}),
    "play": ({"/play/summary", "/eval/model", "/eval/tf", "/eval/scene", "/eval/objects"}, {"rollout.npz"}),
}


def _stamps(msg) -> list[int]:
    """The timestamps a Foxglove message carries (ns)."""
    name = type(msg).DESCRIPTOR.full_name
    if name == "foxglove.SceneUpdate":
        return [e.timestamp.ToNanoseconds() for e in msg.entities] + \
               [d.timestamp.ToNanoseconds() for d in msg.deletions]
    if name == "foxglove.FrameTransforms":
        return [tf.timestamp.ToNanoseconds() for tf in msg.transforms]
    if msg.DESCRIPTOR.fields_by_name.get("timestamp") is not None:
        return [msg.timestamp.ToNanoseconds()]
    return []


def check_mcap(path: str | Path) -> dict:
    """Check ``path`` (see module docstring); returns ``{stage, channels: {topic: count}, attachments,
    first_ns, last_ns}`` or raises :class:`ArtifactError` naming the file and every problem found."""
    import jsonschema
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    art = Artifact(path)
    problems: list[str] = []
    validators, decoders, last_per_channel = {}, {}, {}
    counts: dict[str, int] = {}
    last_ns, first_ns = None, None
    horizon = time.time_ns() + FUTURE_SLACK_NS
    with open(art.path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic, t = channel.topic, int(message.log_time)
            counts[topic] = counts.get(topic, 0) + 1
            first_ns = t if first_ns is None else first_ns
            if not EARLIEST_NS <= t <= horizon:
                problems.append(f"{topic}: log time {t} ns is not a wall-clock time")
            if last_ns is not None and t < last_ns:
                problems.append(f"{topic}: log time {t} ns goes back from {last_ns} ns")
            if channel.id in last_per_channel and t <= last_per_channel[channel.id]:
                problems.append(f"{topic}: log time {t} ns does not increase on its channel")
            last_ns, last_per_channel[channel.id] = max(t, last_ns or t), t
            if schema is None or not schema.data:
                problems.append(f"{topic}: channel has no schema")
                continue
            if channel.message_encoding == "json":
                if channel.id not in validators:
                    body = json.loads(schema.data)
                    if schema.encoding != "jsonschema" or not body.get("properties"):
                        problems.append(f"{topic}: JSON channel without a JSON Schema naming its fields")
                    validators[channel.id] = jsonschema.Draft202012Validator(body)
                err = next(iter(validators[channel.id].iter_errors(json.loads(message.data))), None)
                if err is not None:
                    problems.append(f"{topic}: message does not fit its schema: {err.message} "
                                    f"(at {'/'.join(map(str, err.absolute_path)) or 'top level'})")
            elif channel.message_encoding == "protobuf":
                if channel.id not in decoders:
                    decoders[channel.id] = DecoderFactory().decoder_for("protobuf", schema)
                msg = decoders[channel.id](message.data)
                if any(s != t for s in _stamps(msg)):
                    problems.append(f"{topic}: a {type(msg).DESCRIPTOR.full_name} timestamp differs from its log time")
            else:
                problems.append(f"{topic}: unknown message encoding {channel.message_encoding!r}")
        attachments = {a.name: a for a in reader.iter_attachments()}
    for name, a in attachments.items():
        if name.endswith(".npz"):
            try:
                with np.load(io.BytesIO(a.data), allow_pickle=False) as z:
                    z.files  # noqa: B018  (opens the archive's index)
            except Exception as e:
                problems.append(f"attachment {name}: not a loadable npz ({e})")
    topics, needed = EXPECTED.get(art.meta.stage, (set(), set()))
    problems += [f"missing channel {t}" for t in sorted(topics - set(counts))]
    problems += [f"missing attachment {a}" for a in sorted(needed - set(attachments))]
    if problems:
        shown = "; ".join(dict.fromkeys(problems[:20]))
        raise ArtifactError(f"{art.path}: {len(problems)} problem(s): {shown}")
    return {"stage": art.meta.stage, "channels": counts, "attachments": sorted(attachments),
            "first_ns": first_ns, "last_ns": last_ns}


def main(argv=None) -> int:
    paths = list(sys.argv[1:] if argv is None else argv)
    if not paths:
        print("usage: python -m trackrl.mcap_check FILE.mcap [FILE.mcap ...]", file=sys.stderr)
        return 2
    bad = 0
    for p in paths:
        try:
            r = check_mcap(p)
            print(f"ok  {p}: {r['stage']}, {sum(r['channels'].values())} messages on {len(r['channels'])} "
                  f"channels, {len(r['attachments'])} attachments")
        except ArtifactError as e:
            bad += 1
            print(f"BAD {e}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
