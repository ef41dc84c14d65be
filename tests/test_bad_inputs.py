"""Bad input of every class the hardening issue names (benchmarks/bad_inputs.py runs the full set as
subprocesses): typed configs refused before work, non-finite data skipped and counted, checkpoints
that fall back to the newest loadable one, a relaunch that restores (or refuses, writing nothing)
the run's saved config, deterministic verified artifacts, early checks."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from trackrl_core.artifacts import Artifact, ArtifactWriter
from trackrl_core.cache import cached
from trackrl_core.config_schema import STAGE1, STAGE2, STAGE3
from trackrl_core.errors import ArtifactError, ConfigError, DataError, TrackrlError
from trackrl_core.stage import compose, to_dict
from trackrl_core.validation import validate

REPO = Path(__file__).resolve().parents[1]
PRESETS = [[], ["scale=demo"], ["scale=smoke"], ["scale=gpu"], ["task=cabinet"], ["task=grasp_lift_clutter"],
           ["task=lift_throw"], ["robot=svh"], ["robot=xhand"], ["reward=dense"], ["reward=task"], ["reward=amp"],
           ["reward=dapg_dense"], ["source=dexycb"], ["predictor=tiny"]]


@pytest.mark.parametrize("overrides", PRESETS, ids=lambda o: " ".join(o) or "defaults")
def test_every_shipped_preset_is_valid(overrides):
    validate(compose("run", overrides), STAGE3, probe=False)


@pytest.mark.parametrize("override, message", [
    ("num_envs=abc", r"num_envs='abc': expected an integer >= 1"),
    ("seed=abc", r"seed='abc'"),
    ("num_envs=2.5", r"num_envs=2.5: expected an integer"),
    ("episode_length=0", r"episode_length=0: expected an integer >= 1"),
    ("agent.num_steps_per_env=0", r"agent.num_steps_per_env=0"),
    ("agent.max_iterations=-3", r"agent.max_iterations=-3"),
    ("agent.algorithm.learning_rate=-1e-3", r"agent.algorithm.learning_rate=-0.001: expected a finite number > 0"),
    ("predictor.train.batch_size=0", r"predictor.train.batch_size=0"),
    ("reward.terms.track.weight=nan", r"reward.terms.track.weight=nan"),
    ("reward.terms.energy_arm.weight=inf", r"reward.terms.energy_arm.weight=inf"),
    ("robot.arm_speed=abc", r"robot.arm_speed='abc'"),
    ("sim.solver=pgs", r"sim.solver='pgs': expected one of cg, newton"),
    ("sim.gravity=[0,1]", r"sim.gravity=\[0, 1\]: expected a list of finite numbers \(3 of them\)"),
    ("eval.worlds=99", r"eval.worlds=99: expected <= num_envs"),
    ("device=tpu", r"device='tpu'"),
    ("resume=maybe", r"resume='maybe': expected one of auto, true, false"),
    ("predictor.model.heads=3", r"predictor.model.hidden=512: expected a multiple of predictor.model.heads"),
    ("robot=custom", r"robot.mjcf: required"),
])
def test_bad_values_are_one_line_naming_key_value_and_range(override, message):
    with pytest.raises(ConfigError, match=message) as e:
        validate(compose("run", [override]), STAGE3, probe=False)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("overrides, message", [
    (["task=grasp_lift_clutter", "task.cell=0"], r"task.cell=0: expected a finite number > 0"),
    (["task=grasp_lift_clutter", "task.jitter=-0.1"], r"task.jitter=-0.1: expected a finite number >= 0"),
    (["task=lift_throw", "task.rest_speed=abc"], r"task.rest_speed='abc'"),
    (["task=lift_throw", "task.bin_low=[0.5,0.5]"], r"task.bin_low=\[0.5, 0.5\]: expected <= task.bin_high"),
    (["task=cabinet", "task.success_opening=-1"], r"task.success_opening=-1: expected a finite number > 0"),
    (["task=cabinet", "task.cabinet.width=0"], r"task.cabinet.width=0: expected a finite number > 0"),
    (["robot.home_hand.th_j0=abc"], r"robot.home_hand.th_j0='abc': expected a finite number"),
    (["~task.table_half"], r"task.table_half: missing"),   # the yaml (conf/task/_base.yaml) is its only default
    (["+task.hold_secs=3"], r"task.hold_secs=3: not a key of task=grasp_lift; its keys .*'hold_seconds'"),   # a typo
    (["robot=svh", "+robot.arm_sped=1"], r"robot.arm_sped=1: not a key of robot=svh; its keys .*'arm_speed'"),
])
def test_task_and_robot_keys_the_envs_index_are_checked(overrides, message):
    with pytest.raises(ConfigError, match=message):
        validate(compose("run", overrides), STAGE3, probe=False)


def test_stage_groups_each_validate_their_own_keys(tmp_path):
    validate(compose("data_pipeline", [f"artifacts_dir={tmp_path}"]), STAGE1)
    validate(compose("predictor_train", [f"artifacts_dir={tmp_path}"]), STAGE2)
    with pytest.raises(ConfigError, match="preprocess.split.val_fraction=1.5"):
        validate(compose("data_pipeline", ["preprocess.split.val_fraction=1.5"]), STAGE1, probe=False)
    with pytest.raises(ConfigError, match="predictor.train.lr=-1"):
        validate(compose("predictor_train", ["predictor.train.lr=-1"]), STAGE2, probe=False)


def test_stage3_refuses_before_any_work(tmp_path, monkeypatch):
    """num_envs=abc used to surface only after stages 1-2 were rebuilt; now nothing is built."""
    import runners.train
    from runners.train import train

    built = []
    monkeypatch.setattr(runners.train, "build_stage3", lambda *a, **k: built.append(a) or pytest.fail("built"))
    art = tmp_path / "art"
    for bad, message in [("num_envs=abc", "num_envs='abc'"), ("predictor.model.vocab=10", "predictor.model.vocab=10"),
                         ("predictor.model.num_points=50", "task.num_points=100"), ("seed=4294967296", "seed=")]:
        with pytest.raises(ConfigError, match=message):
            train(compose("run", ["scale=smoke", f"artifacts_dir={art}", bad]), run_dir=tmp_path / "run")
    assert built == [] and not list(art.rglob("*.mcap"))   # no Π_h, no env: refused before the assembly
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(ConfigError, match=r"artifacts_dir=.*: is under .*a_file, which is a file, not a folder"):
        train(compose("run", ["scale=smoke", f"artifacts_dir={tmp_path / 'a_file' / 'art'}"]), run_dir=tmp_path / "r")


def _write(path: Path, payload: int, stamp: str) -> Artifact:
    with ArtifactWriter(path, stage="demo", schema_version=1, config={"a": 1}) as w:
        w.attach_arrays("x.npz", {"x": np.arange(10) * payload})
        w.write("/data", {"v": payload}, schema={"type": "object", "properties": {"v": {"type": "integer"}}})
        w.write("/timing", {"s": stamp}, schema={"type": "object", "properties": {"s": {"type": "string"}}},
                volatile=True)
    return Artifact(path)


def test_identical_content_gives_the_same_digest_and_changes_are_caught(tmp_path):
    a = _write(tmp_path / "a.mcap", 1, "0.1 s")
    time.sleep(1.1)   # another created time, other log times and zip timestamps
    b = _write(tmp_path / "b.mcap", 1, "0.2 s")
    assert a.digest == b.digest and (tmp_path / "a.mcap").read_bytes() != (tmp_path / "b.mcap").read_bytes()
    assert _write(tmp_path / "c.mcap", 2, "0.1 s").digest != a.digest
    data = bytearray((tmp_path / "a.mcap").read_bytes())
    mid = len(data) // 2
    data[mid:mid + 32] = bytes(255 - x for x in data[mid:mid + 32])
    (tmp_path / "a.mcap").write_bytes(bytes(data))
    with pytest.raises(ArtifactError, match="corrupt"):
        Artifact(tmp_path / "a.mcap")
    logs: list[str] = []
    (tmp_path / "demo" / "k").mkdir(parents=True)
    shutil.copy(tmp_path / "a.mcap", tmp_path / "demo" / "k" / "demo.mcap")   # a corrupted cache entry
    rebuilt = cached("demo", "k", tmp_path, lambda p: _write(p, 1, "x"), schema_version=1, log=logs.append)
    assert rebuilt.digest == b.digest and any("unusable, recomputing" in m for m in logs)


def test_stage1_rebuild_is_the_same_digest(human_motion_overrides, human_motion_artifact, tmp_path):
    from data_pipeline import build_human_motion

    over = [o for o in human_motion_overrides if not o.startswith("artifacts_dir")] + [f"artifacts_dir={tmp_path}"]
    again = build_human_motion(compose("data_pipeline", over + ["force=true"]))
    assert again.digest == human_motion_artifact.digest


@pytest.fixture
def raw(human_motion_artifact, tmp_path) -> Path:
    src = Path(list(human_motion_artifact.messages("/summary"))[0]["root"])
    shutil.copytree(src, tmp_path / "dexycb")
    return tmp_path / "dexycb"


def _dexycb(root: Path, *extra):
    return compose("data_pipeline", ["source=dexycb", f"source.root={root}",
                                     f"artifacts_dir={root.parent / 'artifacts'}", *extra])


def _put_nan(path: Path, key: str, index) -> None:
    with np.load(path) as z:
        arrays = {k: z[k].copy() for k in z.files}
    arrays[key][index] = np.nan
    np.savez(path, **arrays)


def test_non_finite_dexycb_arrays_skip_the_sequence_and_are_counted(raw):
    from data_pipeline import build_human_motion, stage_key

    key = stage_key(_dexycb(raw))
    seqs = sorted(raw.glob("*-subject-*/*"))
    for labels in seqs[0].glob("*/labels_000002.npz"):   # every camera's: whichever one is read
        _put_nan(labels, "joint_3d", (0, 3, 0))
    _put_nan(seqs[1] / "pose.npz", "pose_y", (1, 0, 4))
    assert stage_key(_dexycb(raw)) != key        # changed input files: another cache key
    art = build_human_motion(_dexycb(raw))
    s = list(art.messages("/summary"))[0]
    assert s["skipped"] == {"non-finite joints": 1, "non-finite poses": 1}
    assert np.isfinite(art.arrays("motion.npz")["fingertips"]).all()
    with pytest.raises(DataError, match="joint_3d holds NaN/inf"):
        build_human_motion(_dexycb(raw, "strict=true", "force=true"))


def test_stage2_checkpoint_falls_back_to_the_previous_one(tmp_path):
    from predictor.fit import load_checkpoint, previous_checkpoint, save_checkpoint

    model = torch.nn.Linear(2, 2)
    opt = torch.optim.SGD(model.parameters(), lr=0.1)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 1.0)
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, model, opt, sched, 1, 10, [{"epoch": 0}])
    save_checkpoint(path, model, opt, sched, 2, 20, [{"epoch": 0}, {"epoch": 1}])
    assert previous_checkpoint(path).is_file() and not list(tmp_path.glob(".*tmp"))
    path.write_bytes(path.read_bytes()[:100])            # torn by a disk problem
    logs: list[str] = []
    ck, used = load_checkpoint(path, "cpu", logs.append)
    assert used == previous_checkpoint(path) and ck["epoch"] == 1
    assert len(logs) == 1 and "skipping unreadable checkpoint" in logs[0] and str(path) in logs[0]
    assert not path.exists() and (tmp_path / "checkpoint.unreadable.pt").is_file()   # out of the rotation
    previous_checkpoint(path).write_bytes(b"junk")
    assert load_checkpoint(path, "cpu", logs.append) == (None, None) and len(logs) == 2


def test_stage3_resume_walks_back_to_the_newest_loadable_checkpoint(tmp_path):
    from runners.runner import newest_loadable_checkpoint

    for it in (0, 5, 10):
        torch.save({"iter": it, "infos": {}}, tmp_path / f"model_{it}.pt")
    (tmp_path / "model_10.pt").write_bytes(b"garbage")
    logs: list[str] = []
    path, it, saved = newest_loadable_checkpoint(tmp_path, logs.append)
    assert (path.name, it, saved["iter"]) == ("model_5.pt", 5, 5)
    assert len(logs) == 1 and "model_10.pt" in logs[0]
    for p in tmp_path.glob("model_*.pt"):
        p.write_bytes(b"")
    with pytest.raises(TrackrlError, match="none of its checkpoints loads"):
        newest_loadable_checkpoint(tmp_path, logs.append)


@pytest.fixture
def run_folder(tmp_path) -> Path:
    """A run folder as Hydra records it (.hydra/config.yaml, overrides.yaml) for ``scale=smoke``."""
    folder = tmp_path / "run"
    (folder / ".hydra").mkdir(parents=True)
    over = ["scale=smoke", f"artifacts_dir={tmp_path / 'art'}"]
    OmegaConf.save(compose("run", over), folder / ".hydra" / "config.yaml")
    OmegaConf.save(OmegaConf.create(over), folder / ".hydra" / "overrides.yaml")
    return folder


def test_relaunch_restores_the_saved_config_or_refuses_writing_nothing(run_folder):
    from runners.relaunch import restore_run_overrides

    args = restore_run_overrides([f"hydra.run.dir={run_folder}"], log=lambda s: None)
    assert "scale=smoke" in args and compose("run", [a for a in args if not a.startswith("hydra.")])["num_envs"] == 4
    record = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in (run_folder / ".hydra").iterdir()}
    with pytest.raises(ConfigError, match=r"2 key\(s\) differ.*agent.max_iterations: run 2, now 9.*num_envs: run 4, now 8"):
        restore_run_overrides([f"hydra.run.dir={run_folder}", "num_envs=8", "agent.max_iterations=9"])
    with pytest.raises(ConfigError, match="num_envs='abc'"):
        restore_run_overrides([f"hydra.run.dir={run_folder}", "resume=true", "num_envs=abc"])
    assert {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in (run_folder / ".hydra").iterdir()} == record
    more = restore_run_overrides([f"hydra.run.dir={run_folder}", "resume=true", "agent.max_iterations=9"],
                                 log=lambda s: None)
    assert "scale=smoke" in more and more[-2:] == ["agent.max_iterations=9", f"hydra.run.dir={run_folder}"]
    fresh = [f"hydra.run.dir={run_folder}", "resume=false", "num_envs=8"]
    assert restore_run_overrides(fresh) == fresh      # starting over: the config as typed


def test_relaunch_of_a_run_saved_with_the_old_tracking_keys_replays_them_in_todays(tmp_path):
    from runners.relaunch import restore_run_overrides
    from runners.saved_config import with_current_reward

    folder, art = tmp_path / "run", tmp_path / "p.mcap"
    (folder / ".hydra").mkdir(parents=True)
    now = to_dict(compose("run", ["scale=smoke", f"reward.commands.pi_h.artifact={art}"]))
    old = {k: v for k, v in now["reward"].items() if k != "commands"}
    old["terms"] = {**old["terms"], "track": {"func": "runners.tracking:TrackingReward", "weight": 100.0,
                                              "params": {"artifact": str(art), "norm": "l2sq", "scale": 1.0, "dtype": "auto"}}}
    assert with_current_reward({**now, "reward": old})["reward"] == now["reward"]
    OmegaConf.save(OmegaConf.create({**now, "reward": old}), folder / ".hydra" / "config.yaml")
    OmegaConf.save(OmegaConf.create(["scale=smoke", f"reward.terms.track.params.artifact={art}"]),
                   folder / ".hydra" / "overrides.yaml")
    args = restore_run_overrides([f"hydra.run.dir={folder}"], log=lambda s: None)
    assert args == ["scale=smoke", f"reward.commands.pi_h.artifact={art}", f"hydra.run.dir={folder}"]


def test_relaunch_of_a_run_with_a_task_outside_the_package_keeps_its_searchpath(tmp_path):
    from runners.relaunch import restore_run_overrides

    search = f"hydra.searchpath=[file://{REPO / 'tests' / 'conf'}]"
    folder = tmp_path / "run"
    (folder / ".hydra").mkdir(parents=True)
    over = ["scale=smoke", "task=push_brick"]
    OmegaConf.save(compose("run", [search, *over]), folder / ".hydra" / "config.yaml")
    OmegaConf.save(OmegaConf.create(over), folder / ".hydra" / "overrides.yaml")
    OmegaConf.save(OmegaConf.create({"hydra": {"overrides": {"hydra": [search, f"hydra.run.dir={folder}"]}}}),
                   folder / ".hydra" / "hydra.yaml")
    args = restore_run_overrides([f"hydra.run.dir={folder}"], log=lambda s: None)
    assert args == [*over, search, f"hydra.run.dir={folder}"]


def _cli(*args):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "trackrl.run", *args], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=300)


def test_cli_bad_values_are_one_line_before_any_work(tmp_path):
    (tmp_path / "a_file").write_text("x")
    p = _cli("scale=smoke", "num_envs=abc", f"artifacts_dir={tmp_path / 'art'}", f"hydra.run.dir={tmp_path / 'r'}")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines()[-1].startswith("error: invalid config: num_envs='abc'")
    assert not (tmp_path / "art").exists() or not list((tmp_path / "art").rglob("*.mcap"))
    p = _cli("scale=smoke", f"hydra.run.dir={tmp_path / 'a_file' / 'run'}")
    assert p.returncode == 2 and "Traceback" not in p.stderr and "hydra.run.dir=" in p.stderr
