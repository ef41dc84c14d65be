"""Stage 1: read DexYCB (or the synthetic dataset in its layout), clean and resample the hand and
object motion, and write the ``human_motion`` artifact (:mod:`data_pipeline.schema`).

Public API (later stages call :func:`human_motion_artifact` with their own composed config, which
must carry the ``source`` and ``preprocess`` groups and ``artifacts_dir`` (conf/paths), and may carry ``strict``):

    human_motion_artifact(cfg, force=False) -> Artifact   cached stage-1 artifact (built if absent)
    build_human_motion(cfg) -> Artifact                   the same, honouring cfg.force/cfg.strict
    stage_key(cfg) -> str                                 the cache key (source + preprocess + schema)
"""

from __future__ import annotations

import collections
import logging
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from data_pipeline import frames, schema
from data_pipeline.dexycb import DexYCBReader, SequenceError, find_sequences, input_fingerprint
from data_pipeline.hand_motion import Clip, process
from trackrl_core import foxglove
from trackrl_core.artifacts import Artifact, ArtifactWriter
from trackrl_core.cache import artifact_path, artifacts_dir, cache_key, cached
from trackrl_core.errors import ArtifactError, ConfigError, DataError
from trackrl_core.objects import DEXYCB_OBJECTS, surface_points
from trackrl_core.config_schema import STAGE1
from trackrl_core.stage import to_dict
from trackrl_core.validation import validate

log = logging.getLogger(__name__)
CHOICES = {"long_gap": ("split", "skip"), "left_hand": ("mirror", "skip")}


def _sections(cfg) -> tuple[dict, dict]:
    try:
        return dict(to_dict(cfg["source"])), dict(to_dict(cfg["preprocess"]))
    except (KeyError, AttributeError) as e:
        raise ConfigError(f"config needs the 'source' and 'preprocess' groups of stage 1 ({e})") from e


def stage_key(cfg) -> str:
    """Hash of ``source`` + ``preprocess`` + schema version. The synthetic source's ``root`` is left
    out (its data are a function of ``source.generator``); the dexycb source's key adds a fingerprint
    of its input files (:func:`data_pipeline.dexycb.input_fingerprint`: path, size, mtime), so a
    changed file is a cache miss; ``artifacts_dir``/``force``/``strict`` never enter (a strict run does not
    take a cached build that skipped sequences: :func:`_skipped_sequences`)."""
    source, pre = _sections(cfg)
    if source["name"] == "synthetic":
        from data_pipeline.synthetic import GENERATOR_VERSION

        source.pop("root", None)
        source["generator_version"] = GENERATOR_VERSION
    elif source["name"] == "dexycb" and source.get("root") and Path(source["root"]).is_dir():
        source["inputs"] = input_fingerprint(source["root"])
    return cache_key(schema.STAGE, source, pre, schema.SCHEMA_VERSION)


def human_motion_artifact(cfg, *, force: bool = False, strict: bool | None = None) -> Artifact:
    """The stage-1 artifact for ``cfg`` from the cache, or built now (``force`` rebuilds it, and
    regenerates a synthetic dataset)."""
    source, pre = _sections(cfg)
    strict = bool(cfg.get("strict", False)) if strict is None else strict
    key = stage_key(cfg)
    rebuild = force or (strict and _skipped_sequences(artifact_path(artifacts_dir(cfg), schema.STAGE, key)))
    return cached(schema.STAGE, key, artifacts_dir(cfg),
                  lambda path: write_human_motion(path, source, pre, key=key, strict=strict,
                                                  regenerate=force),
                  schema_version=schema.SCHEMA_VERSION, force=rebuild)


def _skipped_sequences(path: Path) -> bool:
    """Whether the cached artifact at ``path`` was built skipping bad sequences. ``strict`` is not in
    the key (a strict and a lenient build of good data are the same artifact, and stage 2 stays a
    cache hit), so a strict run must not take such a build as its own: it builds again, strictly,
    which stops at the first bad sequence, naming it."""
    if not path.is_file():
        return False
    try:
        summary = next(iter(Artifact(path, stage=schema.STAGE).messages(schema.SUMMARY_TOPIC)), {})
    except ArtifactError:
        return False                              # unusable: cached() rebuilds it anyway
    n = int(summary.get("sequences_skipped") or 0)
    if n:
        print(f"[trackrl] strict=true: the cached {path} was built skipping {n} bad sequence(s) "
              f"({', '.join(f'{k}: {v}' for k, v in (summary.get('skipped') or {}).items())}); building it strictly")
    return n > 0


def build_human_motion(cfg) -> Artifact:
    """The stage-1 job: :func:`human_motion_artifact` with ``cfg.force`` and ``cfg.strict``, after the
    config is checked (:func:`trackrl_core.validation.validate`)."""
    validate(cfg, STAGE1)
    return human_motion_artifact(cfg, force=bool(cfg["force"]), strict=bool(cfg["strict"]))


def _check(source: dict, pre: dict) -> None:
    for k, ok in CHOICES.items():
        if pre[k] not in ok:
            raise ConfigError(f"preprocess.{k}={pre[k]!r}: expected one of {ok}")
    if pre["split"]["by"] not in ("subject", "sequence"):
        raise ConfigError(f"preprocess.split.by={pre['split']['by']!r}: expected subject|sequence")
    if not 0 <= float(pre["split"]["val_fraction"]) < 1:
        raise ConfigError("preprocess.split.val_fraction must be in [0, 1)")
    if pre["fps"] is not None and float(pre["fps"]) <= 0 or float(source["fps"]) <= 0:
        raise ConfigError("preprocess.fps and source.fps must be > 0")


def _data_root(source: dict, regenerate: bool) -> tuple[Path, float]:
    if source["name"] == "synthetic":
        from data_pipeline.synthetic import ensure_dataset

        return ensure_dataset(source, force=regenerate)
    if source["name"] == "dexycb":
        if not source["root"]:
            raise ConfigError("source.root: set it to the DexYCB release folder "
                              "(e.g. source.root=/data/dex-ycb)")
        return Path(source["root"]), 0.0
    raise ConfigError(f"source.name={source['name']!r}: expected 'synthetic' or 'dexycb'")


def read_clips(root: Path, source: dict, pre: dict, strict: bool):
    """All clips of the dataset plus (number read, skipped-by-reason counts, flipped sequences)."""
    seq_dirs = find_sequences(root)
    camera = source["camera"]
    reader = DexYCBReader(root, camera=None if camera in (None, "master") else camera)
    clips: list[Clip] = []
    skipped: collections.Counter = collections.Counter()
    flipped = 0
    for seq_dir in tqdm(seq_dirs, desc="DexYCB sequences", unit="seq", mininterval=1.0):
        try:
            raw = reader.read(seq_dir)
            clips += process(raw, pre, float(source["fps"]))
            flipped += raw.table_flipped
        except SequenceError as e:
            if strict:
                raise
            skipped[e.reason] += 1
            log.warning("skipping sequence %s: %s", seq_dir, e)
    if not clips:
        raise DataError(f"{root}: none of its {len(seq_dirs)} sequences is usable "
                        f"(skipped: {dict(skipped)})")
    return clips, len(seq_dirs), skipped, flipped


def assign_splits(clips: list[Clip], split: dict) -> np.ndarray:
    """0 train / 1 val per clip, by subject or by source sequence, seeded; clips of one sequence
    share a split. At least one group goes to val when val_fraction > 0 and there are >= 2."""
    group = [c.subject if split["by"] == "subject" else c.name.split("#")[0] for c in clips]
    names = sorted(set(group))
    rng = np.random.default_rng(int(split["seed"]))
    frac = float(split["val_fraction"])
    n_val = 0 if frac == 0 or len(names) < 2 else max(1, int(round(frac * len(names))))
    val = {names[i] for i in rng.permutation(len(names))[:n_val]}
    return np.array([g in val for g in group], np.int64)


def write_human_motion(path: Path, source: dict, pre: dict, *, key: str, strict: bool,
                       regenerate: bool = False) -> None:
    _check(source, pre)
    root, gen_s = _data_root(source, regenerate)
    t0 = time.perf_counter()
    clips, n_read, skipped, flipped = read_clips(root, source, pre, strict)
    fps = float(pre["fps"] or source["fps"])
    splits = assign_splits(clips, pre["split"])
    ids = sorted({int(i) for c in clips for i in c.object_ids})
    models = root / "models"
    points = np.stack([surface_points(DEXYCB_OBJECTS[i], schema.NUM_POINTS,
                                      int(pre["points_seed"]), models_dir=models) for i in ids])
    motion = _concat(clips, splits)
    T = int(motion["seq_start"][-1])
    summary = {
        "source": source["name"], "root": str(root), "sequences_read": n_read,
        "sequences_kept": len({c.name.split("#")[0] for c in clips}),
        "sequences_skipped": int(sum(skipped.values())), "skipped": dict(sorted(skipped.items())),
        "clips": len(clips), "frames": T, "fps": fps, "seconds": round(T / fps, 2),
        "objects": len(ids), "mirrored": int(motion["seq_mirrored"].sum()),
        "table_flipped_sequences": int(flipped),
        "train_clips": int((splits == 0).sum()), "val_clips": int((splits == 1).sum()),
        "val_groups": sorted({c.subject if pre["split"]["by"] == "subject" else c.name
                              for c, s in zip(clips, splits) if s}),
        "generation_s": round(gen_s, 2), "preprocess_s": round(time.perf_counter() - t0, 2),
    }
    with ArtifactWriter(path, stage=schema.STAGE, schema_version=schema.SCHEMA_VERSION,
                        config={"source": source, "preprocess": pre}, upstream={}, key=key) as w:
        w.attach_arrays(schema.MOTION_ATTACHMENT, motion)
        w.attach_arrays(schema.OBJECTS_ATTACHMENT, {"ids": np.array(ids, np.int64),
                                                    "points": points.astype(np.float32)})
        for i, (c, s) in enumerate(zip(clips, splits)):
            w.write(schema.SEQUENCES_TOPIC, {
                "index": i, "name": c.name, "subject": c.subject, "split": ["train", "val"][s],
                "goal": int(c.goal), "object_ids": [int(x) for x in c.object_ids],
                "num_frames": c.num_frames, "fps": fps, "mirrored": bool(c.mirrored),
                "source_start_frame": c.source_start_frame, "table_flipped": c.table_flipped,
            }, schema=schema.SEQUENCE_JSON_SCHEMA)
        summary["preprocess_s"] = round(time.perf_counter() - t0, 2)
        # volatile: its generation/preprocess seconds differ between identical builds (the counts in it
        # follow from the arrays and sequences, which the content digest covers)
        w.write(schema.SUMMARY_TOPIC, summary, schema=schema.SUMMARY_JSON_SCHEMA, volatile=True)
        _write_viz(w, clips[: int(pre["viz_sequences"])], dict(zip(ids, points)), fps)
    print(format_summary(summary))


def _concat(clips: list[Clip], splits: np.ndarray) -> dict[str, np.ndarray]:
    K = schema.MAX_OBJECTS
    starts = np.cumsum([0] + [c.num_frames for c in clips]).astype(np.int64)
    T = int(starts[-1])
    obj_pos = np.zeros((T, K, 3), np.float32)
    obj_quat = np.zeros((T, K, 4), np.float32)
    obj_quat[..., 0] = 1.0
    seq_ids = np.zeros((len(clips), K), np.int64)
    for s, c in enumerate(clips):
        k = len(c.object_ids)
        obj_pos[starts[s]:starts[s + 1], :k] = c.object_pos
        obj_quat[starts[s]:starts[s + 1], :k] = c.object_quat
        seq_ids[s, :k] = c.object_ids
    return {
        "fingertips": np.concatenate([c.fingertips for c in clips]).astype(np.float32),
        "wrist": np.concatenate([c.wrist for c in clips]).astype(np.float32),
        "object_pos": obj_pos, "object_quat": obj_quat, "seq_start": starts,
        "seq_object_ids": seq_ids, "seq_goal": np.array([c.goal for c in clips], np.int64),
        "seq_split": splits.astype(np.int64),
        "seq_mirrored": np.array([c.mirrored for c in clips], bool),
    }


def _write_viz(w: ArtifactWriter, clips: list[Clip], clouds: dict, fps: float) -> None:
    """Fingertips, wrist and object clouds of a few clips, back to back at the control rate."""
    frame, start = 0, w.timeline()
    for c in clips:
        for t in range(c.num_frames):
            t_ns = start + int(round(frame / fps * 1e9))
            ents = {"fingertips": (c.fingertips[t], (0.9, 0.2, 0.2, 1.0)),
                    "wrist": (c.wrist[t][None], (0.5, 0.5, 0.5, 1.0))}
            for k, oid in enumerate(c.object_ids):
                R = frames.quat_to_matrix(c.object_quat[t, k])
                ents[f"object_{k}"] = (clouds[int(oid)] @ R.T + c.object_pos[t, k],
                                       foxglove.PALETTE[k % len(foxglove.PALETTE)])
            msg = foxglove.scene_update(t_ns, ents, sphere_size=0.006, frame_id=schema.FRAME_ID,
                                        sizes={"fingertips": 0.015, "wrist": 0.02},
                                        delete_all=(t == 0))
            w.write_proto(schema.VIZ_TOPIC, msg, log_time_ns=t_ns, volatile=True)   # stamped with t_ns
            frame += 1
        frame += int(fps)  # a one-second pause between clips


def format_summary(s: dict) -> str:
    rows = [("source", f"{s['source']} ({s['root']})"), ("sequences read", s["sequences_read"]),
            ("sequences kept", s["sequences_kept"]), ("sequences skipped", s["sequences_skipped"])]
    rows += [(f"  skipped: {r}", n) for r, n in s["skipped"].items()]
    rows += [("clips (train / val)", f"{s['clips']} ({s['train_clips']} / {s['val_clips']})"),
             ("frames", f"{s['frames']} at {s['fps']:g} Hz"), ("seconds of motion", s["seconds"]),
             ("objects", s["objects"]), ("mirrored left hands", s["mirrored"]),
             ("flipped table frames", s["table_flipped_sequences"]),
             ("generation s / preprocess s", f"{s['generation_s']} / {s['preprocess_s']}")]
    width = max(len(r[0]) for r in rows)
    lines = ["human_motion summary", "-" * (width + 24)]
    lines += [f"{name:<{width}}  {value}" for name, value in rows]
    return "\n".join(lines)
