"""trackrl_core.artifacts: round trip, validation errors, atomic writes under SIGKILL, caching."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from trackrl_core import foxglove
from trackrl_core.artifacts import Artifact, ArtifactWriter
from trackrl_core.cache import artifact_path, cache_key, cached
from trackrl_core.errors import ArtifactError
from trackrl_core.schemas import INT, INT_LIST, STR, obj

NUMBERS = obj({"i": INT, "arr": INT_LIST})


def _write(path: Path, **kw) -> Path:
    with ArtifactWriter(path, stage=kw.get("stage", "demo"), schema_version=kw.get("version", 3),
                        config={"a": 1, "nested": {"b": [1, 2]}}, upstream={"up": "abc"},
                        key="k1") as w:
        t0 = w.timeline()
        for i in range(5):
            w.write("/numbers", {"i": i, "arr": np.arange(i)}, log_time_ns=t0 + i * 10, schema=NUMBERS)
        w.write("/other", {"text": "hello"}, schema=obj({"text": STR}))
        t = w.timeline()
        w.write_proto("/viz/scene", foxglove.scene_update(
            t, {"tips": (np.eye(3), (1.0, 0.0, 0.0, 1.0))}, 0.01), log_time_ns=t)
        w.attach_arrays("data.npz", {"x": np.arange(6, dtype=np.float32).reshape(2, 3),
                                     "ids": np.array([3, 1], np.int64)})
        w.attach_torch("weights.pt", {"w": __import__("torch").ones(2, 2)})
    return path


def test_round_trip(tmp_path):
    art = Artifact(_write(tmp_path / "demo.mcap"), stage="demo", schema_version=3)
    assert art.meta.config == {"a": 1, "nested": {"b": [1, 2]}}
    assert art.meta.upstream == {"up": "abc"} and art.meta.key == "k1" and art.meta.git_rev
    assert art.topics() == {"/numbers": 5, "/other": 1, "/viz/scene": 1}
    assert [m["i"] for m in art.messages("/numbers")] == list(range(5))
    assert list(art.messages("/numbers"))[3]["arr"] == [0, 1, 2]
    scene = next(iter(art.messages("/viz/scene")))
    assert scene.entities[0].id == "tips" and len(scene.entities[0].spheres) == 3
    assert scene.entities[0].spheres[1].pose.position.y == 1.0
    arrays = art.arrays("data.npz")
    np.testing.assert_array_equal(arrays["x"], np.arange(6, dtype=np.float32).reshape(2, 3))
    assert arrays["ids"].dtype == np.int64
    assert art.torch("weights.pt")["w"].sum().item() == 4
    with pytest.raises(ArtifactError, match="has no attachment 'missing.npz'"):
        art.attachment("missing.npz")
    assert len(art.digest) == 64


def test_point_cloud_message():
    msg = foxglove.point_cloud(5, np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]))
    assert msg.point_stride == 12 and [f.name for f in msg.fields] == ["x", "y", "z"]
    np.testing.assert_array_equal(np.frombuffer(msg.data, np.float32), [1, 2, 3, 4, 5, 6])


def test_truncated_file(tmp_path):
    path = _write(tmp_path / "demo.mcap")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ArtifactError, match=r"demo.mcap: truncated or incomplete MCAP file"):
        Artifact(path)


def test_not_mcap_and_missing(tmp_path):
    (tmp_path / "x.mcap").write_text("hello world, not mcap")
    with pytest.raises(ArtifactError, match="not an MCAP file"):
        Artifact(tmp_path / "x.mcap")
    with pytest.raises(ArtifactError, match="artifact not found"):
        Artifact(tmp_path / "absent.mcap")


def test_wrong_schema_version_and_stage(tmp_path):
    path = _write(tmp_path / "demo.mcap")
    with pytest.raises(ArtifactError, match=r"schema version 3, this trackrl reads version 4"):
        Artifact(path, stage="demo", schema_version=4)
    with pytest.raises(ArtifactError, match=r"is a 'demo' artifact, expected 'predictor'"):
        Artifact(path, stage="predictor")


def test_exception_inside_writer_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError):
        with ArtifactWriter(tmp_path / "demo.mcap", stage="demo", schema_version=1,
                            config={}) as w:
            w.write("/x", {"i": 1}, schema=obj({"i": INT}))
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


WRITER = textwrap.dedent("""
    import sys, numpy as np
    from trackrl_core.artifacts import ArtifactWriter
    from trackrl_core.schemas import INT, obj
    with ArtifactWriter(sys.argv[1], stage="demo", schema_version=1, config={}) as w:
        w.attach_arrays("big.npz", {"x": np.random.default_rng(0).random((200, 1000))})
        for i in range(10 ** 9):
            w.write("/tick", {"i": i}, schema=obj({"i": INT}))
            if i == 1000:
                print("writing", flush=True)
""")


def test_atomic_write_under_sigkill(tmp_path):
    target = tmp_path / "out" / "demo.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(target)], stdout=subprocess.PIPE,
                            text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        assert proc.stdout.readline().strip() == "writing"
        time.sleep(0.2)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    leftovers = list(target.parent.iterdir())
    assert leftovers and not any(p.name.endswith(".mcap") for p in leftovers)  # only the tmp file
    with pytest.raises(ArtifactError, match="artifact not found"):
        Artifact(target)


def test_cached_hit_force_and_corrupt(tmp_path):
    calls = []

    def make(path):
        calls.append(path)
        _write(path, stage="demo", version=3)

    logs = []
    key = cache_key({"cfg": 1}, 3)
    assert key == cache_key({"cfg": 1}, 3) and key != cache_key({"cfg": 2}, 3)
    a = cached("demo", key, tmp_path, make, schema_version=3, log=logs.append)
    assert a.path == artifact_path(tmp_path, "demo", key) and len(calls) == 1
    b = cached("demo", key, tmp_path, make, schema_version=3, log=logs.append)
    assert len(calls) == 1 and "cache hit" in logs[-1] and b.path == a.path
    cached("demo", key, tmp_path, make, schema_version=3, force=True, log=logs.append)
    assert len(calls) == 2 and "cache hit" not in logs[-1]
    a.path.write_bytes(a.path.read_bytes()[:100])         # a damaged cache entry is rebuilt
    c = cached("demo", key, tmp_path, make, schema_version=3, log=logs.append)
    assert len(calls) == 3 and any("unusable" in m for m in logs) and c.meta.stage == "demo"
