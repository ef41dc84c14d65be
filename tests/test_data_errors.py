"""Bad DexYCB input: one clear DataError naming the file and what was expected; a problem confined
to one sequence skips it (counted by reason) unless strict=true."""

import logging
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from data_pipeline import build_human_motion
from trackrl_core.errors import DataError
from trackrl_core.stage import compose

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def raw(human_motion_artifact, tmp_path) -> Path:
    """A private copy of the small synthetic data set, to break."""
    src = Path(list(human_motion_artifact.messages("/summary"))[0]["root"])
    dst = tmp_path / "dexycb"
    shutil.copytree(src, dst)
    return dst


def _build(root: Path, *extra: str):
    return build_human_motion(compose("data_pipeline", [
        "source=dexycb", f"source.root={root}", f"artifacts_dir={root.parent / 'artifacts'}",
        *extra]))


def _first_sequence(root: Path) -> Path:
    return sorted(root.glob("*-subject-*/*"))[0]


def _summary(art) -> dict:
    return list(art.messages("/summary"))[0]


def _edit_meta(seq: Path, **changes) -> Path:
    meta = seq / "meta.yml"
    data = yaml.safe_load(meta.read_text())
    data.update(changes)
    meta.write_text(yaml.safe_dump(data))
    return meta


def test_missing_root(tmp_path):
    with pytest.raises(DataError, match=r"nowhere does not exist.*source.root"):
        _build(tmp_path / "nowhere")


def test_root_without_sequences(tmp_path):
    (tmp_path / "empty" / "calibration").mkdir(parents=True)
    with pytest.raises(DataError, match=r"empty holds no sequences"):
        _build(tmp_path / "empty")


def test_missing_meta_skips_or_fails(raw, caplog):
    seq = _first_sequence(raw)
    (seq / "meta.yml").unlink()
    with pytest.raises(DataError, match=rf"{seq / 'meta.yml'}: file missing"):
        _build(raw, "strict=true")
    with caplog.at_level(logging.WARNING):
        art = _build(raw)
    s = _summary(art)
    assert s["skipped"] == {"missing meta.yml": 1} and s["sequences_kept"] == 7
    assert any(seq.name in r.getMessage() for r in caplog.records if r.levelno == logging.WARNING)
    assert seq.name not in {q["name"].split("/")[1].split("#")[0] for q in art.messages("/sequences")}


def test_strict_after_a_lenient_build_is_no_silent_cache_hit(raw, capsys):
    seq = _first_sequence(raw)
    (seq / "meta.yml").unlink()
    lenient = _build(raw)
    assert _summary(lenient)["skipped"] == {"missing meta.yml": 1}
    with pytest.raises(DataError, match=rf"{seq / 'meta.yml'}: file missing"):
        _build(raw, "strict=true")                  # the cached lenient build is not strict's
    assert "built skipping 1 bad sequence(s) (missing meta.yml: 1)" in capsys.readouterr().out
    assert _build(raw).digest == lenient.digest     # the lenient artifact is still there, a cache hit


def test_root_that_is_a_file_is_named_as_one(tmp_path):
    (tmp_path / "release.zip").write_bytes(b"PK")
    with pytest.raises(DataError, match=r"release.zip is a file \(expected the raw release folder"):
        _build(tmp_path / "release.zip")


@pytest.mark.parametrize("break_it, reason", [
    (lambda seq: (seq / "meta.yml").write_bytes(b"\xff\xfe: [unclosed"), "bad meta.yml"),   # there, unreadable
    (lambda seq: _edit_meta(seq, num_frames=0), "no frames"),
], ids=["unreadable-meta", "zero-frames"])
def test_each_skip_is_counted_under_its_own_cause(raw, break_it, reason):
    break_it(_first_sequence(raw))
    assert _summary(_build(raw))["skipped"] == {reason: 1}


def test_missing_calibration_folder(raw):
    meta = _edit_meta(_first_sequence(raw), extrinsics="20991231_000000")
    with pytest.raises(DataError, match=rf"{meta}: names calibration 'extrinsics: 20991231_000000'"
                                        r".*extrinsics_20991231_000000 does not exist"):
        _build(raw, "strict=true")
    assert _summary(_build(raw))["skipped"] == {"missing calibration": 1}


@pytest.mark.parametrize("what", ["no_joint_3d", "wrong_shape"])
def test_bad_labels(raw, what):
    seq = _first_sequence(raw)
    master = yaml.safe_load((seq / "meta.yml").read_text())["serials"][0]
    path = seq / master / "labels_000010.npz"
    if what == "no_joint_3d":
        np.savez(path, joint_2d=np.zeros((1, 21, 2), np.float32))
        pattern = rf"{path}: no 'joint_3d' array \(expected float32 \[1, 21, 3\]"
    else:
        np.savez(path, joint_3d=np.zeros((21, 3), np.float32))
        pattern = rf"{path}: joint_3d has shape \(21, 3\), expected \[1, 21, 3\]"
    with pytest.raises(DataError, match=pattern):
        _build(raw, "strict=true")
    assert _summary(_build(raw))["skipped"] == {"bad labels": 1}


def test_unknown_ycb_id(raw):
    meta = _edit_meta(_first_sequence(raw), ycb_ids=[4, 99])
    with pytest.raises(DataError, match=rf"{meta}: unknown ycb id\(s\) \[99\].*1-21"):
        _build(raw, "strict=true")
    assert _summary(_build(raw))["skipped"] == {"unknown object id": 1}


def test_unreadable_mesh(raw):
    obj = sorted((raw / "models").glob("*/textured_simple.obj"))[0]
    obj.write_bytes(b"not a mesh\x00\x01")
    with pytest.raises(DataError, match=rf"{obj}: mesh has no triangles"):
        _build(raw)


def test_every_sequence_bad(raw):
    for seq in raw.glob("*-subject-*/*"):
        (seq / "pose.npz").unlink()
    with pytest.raises(DataError, match=r"none of its 8 sequences is usable.*missing poses"):
        _build(raw)


def test_cli_reports_one_line_without_traceback(tmp_path):
    out = subprocess.run([sys.executable, "-m", "data_pipeline", "source=dexycb",
                          f"source.root={tmp_path / 'absent'}", f"artifacts_dir={tmp_path}"],
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert f"error: DexYCB root {tmp_path / 'absent'} does not exist" in out.stderr
    assert "Traceback" not in out.stderr
    assert not list(tmp_path.rglob("*.mcap"))
