"""Stage 1 end to end on a small synthetic DexYCB-layout data set (see conftest.py)."""

import json
import subprocess
import sys
import shutil
from pathlib import Path

import numpy as np
import pytest

from data_pipeline import build_human_motion, frames, schema, stage_key
from trackrl_core.stage import CONF_DIR, compose

REPO = Path(__file__).resolve().parents[1]


def _summary(art) -> dict:
    return list(art.messages(schema.SUMMARY_TOPIC))[0]


def test_artifact_matches_schema(human_motion_artifact):
    art = human_motion_artifact
    assert art.meta.stage == "human_motion" and art.meta.schema_version == 1
    assert set(art.meta.config) == {"source", "preprocess"} and art.meta.upstream == {}
    m = art.arrays(schema.MOTION_ATTACHMENT)
    S, T, K = len(m["seq_goal"]), int(m["seq_start"][-1]), schema.MAX_OBJECTS
    assert m["fingertips"].shape == (T, 5, 3) and m["fingertips"].dtype == np.float32
    assert m["wrist"].shape == (T, 3) and m["object_pos"].shape == (T, K, 3)
    assert m["object_quat"].shape == (T, K, 4) and m["object_quat"].dtype == np.float32
    assert m["seq_start"].shape == (S + 1,) and m["seq_start"][0] == 0
    assert np.all(np.diff(m["seq_start"]) > 0)
    assert m["seq_object_ids"].shape == (S, K) and m["seq_split"].dtype == np.int64
    assert m["seq_mirrored"].dtype == bool and m["seq_mirrored"].any()
    np.testing.assert_allclose(np.linalg.norm(m["object_quat"], axis=-1), 1.0, atol=1e-5)
    # padding rows are zeros / identity; the goal is one of the scene's objects
    pad = m["seq_object_ids"] == 0
    for s in range(S):
        sl = slice(m["seq_start"][s], m["seq_start"][s + 1])
        assert np.all(m["object_pos"][sl][:, pad[s]] == 0)
        assert np.all(m["object_quat"][sl][:, pad[s], 0] == 1)
        assert m["seq_goal"][s] in m["seq_object_ids"][s]
    objs = art.arrays(schema.OBJECTS_ATTACHMENT)
    assert objs["points"].shape == (len(objs["ids"]), 100, 3)
    assert set(objs["ids"]) == set(m["seq_object_ids"][m["seq_object_ids"] > 0])
    # table frame: z up, table at 0 -> fingertips and objects are above the table
    assert np.percentile(m["fingertips"][..., 2], 1) > -0.01
    seqs = list(art.messages(schema.SEQUENCES_TOPIC))
    assert [s["index"] for s in seqs] == list(range(S))
    assert [s["num_frames"] for s in seqs] == np.diff(m["seq_start"]).tolist()
    assert [s["split"] == "val" for s in seqs] == m["seq_split"].astype(bool).tolist()
    assert all(s["fps"] == 20 for s in seqs)


def test_summary_counts_and_split(human_motion_artifact):
    art = human_motion_artifact
    s = _summary(art)
    m = art.arrays(schema.MOTION_ATTACHMENT)
    assert s["sequences_read"] == 8 and s["sequences_kept"] + s["sequences_skipped"] == 8
    assert s["frames"] == int(m["seq_start"][-1]) and s["seconds"] == pytest.approx(s["frames"] / 20)
    assert s["table_flipped_sequences"] > 0 and s["mirrored"] == int(m["seq_mirrored"].sum())
    assert s["clips"] > s["sequences_kept"]  # a long gap split at least one sequence
    seqs = list(art.messages(schema.SEQUENCES_TOPIC))
    train = {q["subject"] for q in seqs if q["split"] == "train"}
    val = {q["subject"] for q in seqs if q["split"] == "val"}
    assert train and val and not train & val and sorted(val) == s["val_groups"]


def test_split_by_sequence_keeps_clips_together(human_motion_overrides):
    cfg = compose("data_pipeline", human_motion_overrides + [
        "preprocess.split.by=sequence", "preprocess.split.val_fraction=0.4"])
    seqs = list(build_human_motion(cfg).messages(schema.SEQUENCES_TOPIC))
    by_seq = {}
    for q in seqs:
        by_seq.setdefault(q["name"].split("#")[0], set()).add(q["split"])
    assert all(len(v) == 1 for v in by_seq.values())
    assert sum(v == {"val"} for v in by_seq.values()) == round(0.4 * len(by_seq))


def test_reader_recovers_ground_truth(human_motion_overrides):
    """Non-master camera, source rate (no resampling): fingertips/wrist < 1 mm, objects < 1 mm and
    < 0.5 deg against the generator's table-frame truth, through the flip and the mirroring."""
    cfg = compose("data_pipeline", human_motion_overrides + ["preprocess.fps=30", "source.camera=1"])
    art = build_human_motion(cfg)
    m = art.arrays(schema.MOTION_ATTACHMENT)
    gt = np.load(Path(_summary(art)["root"]) / "ground_truth.npz")
    names = list(gt["names"])
    checked_flipped = checked_mirrored = 0
    for q in art.messages(schema.SEQUENCES_TOPIC):
        i = names.index(q["name"].split("#")[0])
        a, b = m["seq_start"][q["index"]], m["seq_start"][q["index"] + 1]
        g0 = gt["seq_start"][i] + q["source_start_frame"]
        sl = slice(g0, g0 + b - a)
        tips, wrist, pos, quat = (gt[k][sl] for k in ("fingertips", "wrist", "object_pos",
                                                     "object_quat"))
        assert q["mirrored"] == bool(gt["left"][i]) and q["table_flipped"] == bool(gt["tag_flipped"][i])
        if q["mirrored"]:
            tips, wrist = frames.mirror_positions(tips), frames.mirror_positions(wrist)
            pos, quat = frames.mirror_positions(pos), frames.mirror_quats(quat)
        seen = gt["present"][sl]
        assert np.abs(m["fingertips"][a:b][seen] - tips[seen]).max() < 1e-3
        assert np.abs(m["wrist"][a:b][seen] - wrist[seen]).max() < 1e-3
        k = int((gt["object_ids"][i] > 0).sum())
        assert m["seq_object_ids"][q["index"]].tolist() == gt["object_ids"][i].tolist()
        assert m["seq_goal"][q["index"]] == gt["goal"][i]
        assert np.abs(m["object_pos"][a:b, :k] - pos[:, :k]).max() < 1e-3
        R_hat = frames.quat_to_matrix(m["object_quat"][a:b, :k].astype(np.float64))
        R = frames.quat_to_matrix(quat[:, :k])
        cos = (np.einsum("fkij,fkij->fk", R_hat, R) - 1) / 2
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.5
        # filled gap frames stay close to the truth (linear fill of smooth motion)
        if (~seen).any():
            assert np.abs(m["fingertips"][a:b][~seen] - tips[~seen]).max() < 0.03
        checked_flipped += q["table_flipped"]
        checked_mirrored += q["mirrored"]
    assert checked_flipped and checked_mirrored


def test_cache_hit_and_force(human_motion_overrides, human_motion_artifact, capsys, tmp_path):
    cfg = compose("data_pipeline", human_motion_overrides)
    capsys.readouterr()
    again = build_human_motion(cfg)
    assert "cache hit" in capsys.readouterr().out
    assert again.path == human_motion_artifact.path
    assert again.path == Path(cfg.artifacts_dir).absolute() / "human_motion" / stage_key(cfg) / \
        "human_motion.mcap"
    # force=true rewrites the artifact: do it in a private cache (a copy of the shared one), so
    # the session fixture's file — whose digest later stages' tests compare with — stays as it is.
    private = tmp_path / "artifacts"
    shutil.copytree(Path(cfg.artifacts_dir), private)
    mine = [o for o in human_motion_overrides if not o.startswith("artifacts_dir=")]
    mine.append(f"artifacts_dir={private}")
    again = build_human_motion(compose("data_pipeline", mine))
    assert "cache hit" in capsys.readouterr().out
    forced = build_human_motion(compose("data_pipeline", mine + ["force=true"]))
    out = capsys.readouterr().out
    assert "cache hit" not in out and "wrote human_motion artifact" in out
    assert forced.path == again.path
    assert forced.arrays("motion.npz")["fingertips"].tobytes() == \
        again.arrays("motion.npz")["fingertips"].tobytes()


def test_cache_key_ignores_run_options(human_motion_overrides):
    key = stage_key(compose("data_pipeline", human_motion_overrides))
    assert stage_key(compose("data_pipeline", human_motion_overrides + [
        "force=true", "strict=true", "artifacts_dir=/elsewhere", "source.root=/other"])) == key
    assert stage_key(compose("data_pipeline", human_motion_overrides + ["preprocess.fps=10"])) != key
    assert stage_key(compose("data_pipeline", human_motion_overrides + [
        "source.generator.seed=1"])) != key


@pytest.mark.parametrize("source", ["synthetic", "dexycb"])
def test_every_source_config_composes(source):
    cfg = compose("data_pipeline", [f"source={source}", "source.root=/data/dex-ycb"])
    assert cfg.source.name == source and cfg.preprocess.fps == 20 and cfg.source.fps == 30
    assert {p.stem for p in (CONF_DIR / "source").glob("*.yaml")} == {"synthetic", "dexycb"}


def test_cli_prints_job_config():
    out = subprocess.run([sys.executable, "-m", "data_pipeline", "--cfg", "job", "source=dexycb",
                          "source.root=/data/dex-ycb"], cwd=REPO, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert "name: dexycb" in out.stdout and "root: /data/dex-ycb" in out.stdout


def test_plain_mcap_reader_sees_documented_channels(human_motion_artifact):
    from mcap.reader import make_reader

    with open(human_motion_artifact.path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        counts = summary.statistics.channel_message_counts
        attachments = {a.name for a in reader.iter_attachments()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert set(topics) == {"/sequences", "/summary", "/viz/scene"}
    assert topics["/sequences"].message_encoding == "json"
    assert summary.schemas[topics["/viz/scene"].schema_id].name == "foxglove.SceneUpdate"
    assert attachments == {"motion.npz", "objects.npz"}
    assert json.loads(meta["trackrl"]["stage"]) == "human_motion"
    m = human_motion_artifact.arrays("motion.npz")
    assert counts[topics["/sequences"].id] == len(m["seq_goal"])
    assert counts[topics["/summary"].id] == 1
    viz_frames = int(np.diff(m["seq_start"])[:3].sum())
    assert counts[topics["/viz/scene"].id] == viz_frames


def test_viz_scene_shows_fingertips_and_objects(human_motion_artifact):
    art = human_motion_artifact
    m = art.arrays("motion.npz")
    first = next(iter(art.messages("/viz/scene")))
    ents = {e.id: e for e in first.entities}
    assert len(first.deletions) == 1
    assert {"fingertips", "wrist"} <= set(ents) and all(e.frame_id == "table" for e in ents.values())
    tips = np.array([[s.pose.position.x, s.pose.position.y, s.pose.position.z]
                     for s in ents["fingertips"].spheres])
    np.testing.assert_allclose(tips, m["fingertips"][0], atol=1e-6)
    n_obj = int((m["seq_object_ids"][0] > 0).sum())
    assert sum(k.startswith("object_") for k in ents) == n_obj
    assert len(ents["object_0"].spheres) == 100


def _dexycb_overrides(art, tmp_path) -> list[str]:
    return ["source=dexycb", f"source.root={_summary(art)['root']}",
            f"artifacts_dir={tmp_path / 'artifacts'}"]


def test_skip_options_count_reasons(human_motion_artifact, tmp_path):
    s = _summary(build_human_motion(compose("data_pipeline", _dexycb_overrides(
        human_motion_artifact, tmp_path) + ["preprocess.left_hand=skip", "preprocess.long_gap=skip"])))
    base = _summary(human_motion_artifact)
    assert s["skipped"].get("left hand", 0) > 0 and s["skipped"].get("long hand gap", 0) > 0
    assert s["mirrored"] == 0 and s["clips"] == s["sequences_kept"] < base["sequences_kept"]
    assert s["sequences_kept"] + s["sequences_skipped"] == s["sequences_read"] == 8


def test_camera_by_serial_matches_master(human_motion_artifact, tmp_path):
    root = Path(_summary(human_motion_artifact)["root"])
    import yaml

    meta = yaml.safe_load(next(root.glob("*-subject-01/*/meta.yml")).read_text())
    over = _dexycb_overrides(human_motion_artifact, tmp_path)
    by_master = build_human_motion(compose("data_pipeline", over)).arrays("motion.npz")
    # subject 01's second labelled camera, named by serial; other subjects lack it -> skipped
    art = build_human_motion(compose("data_pipeline", over + [f"source.camera={meta['serials'][1]}"]))
    s = _summary(art)
    assert s["skipped"] == {"missing camera": 4}
    m = art.arrays("motion.npz")
    n = int(m["seq_start"][-1])
    np.testing.assert_allclose(m["fingertips"], by_master["fingertips"][:n], atol=1e-5)


@pytest.mark.parametrize("override, message", [
    ("preprocess.long_gap=drop", r"preprocess.long_gap='drop': expected one of split, skip"),
    ("preprocess.split.by=day", r"preprocess.split.by='day'"),
    ("source.root=null", r"source.root: set it to the DexYCB release folder"),
])
def test_bad_config_values(human_motion_artifact, tmp_path, override, message):
    from trackrl_core.errors import ConfigError

    with pytest.raises(ConfigError, match=message):
        build_human_motion(compose("data_pipeline", _dexycb_overrides(
            human_motion_artifact, tmp_path) + [override]))
