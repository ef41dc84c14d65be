"""The cases of ``benchmarks/bad_inputs.py`` and the fixtures they share (:class:`Work`).

Each :class:`Case` is one command line: ``stage`` (data | predictor | run), the overrides of the bad
input, what a correct trackrl does with it (``expect``: a clear ``error`` naming ``names``, or
``handled``: exit 0 and ``check`` holds), and optional ``setup`` (make the bad file) and ``after``
(what must not have changed) hooks. ``base``: which overrides come first (``synthetic``: the small
generated data set and its artifacts; ``dexycb``: only artifacts_dir; ``bare``: none, the command as
a user types it).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

SMALL_DATA = ["source.generator.num_sequences=8", "source.generator.num_subjects=2"]
SMOKE_PREDICTOR = ["predictor=tiny", "predictor.model.context=4", "predictor.model.hidden=32",
                   "predictor.model.pointnet=[16,32]", "predictor.train.window=16", "predictor.train.batch_size=8",
                   "predictor.train.warmup_steps=10", "predictor.train.epochs=2", "predictor.eval.stride=6",
                   "predictor.eval.horizons=[2,5]", "predictor.eval.guidance.horizons=[5]",
                   "predictor.eval.guidance.hold_steps=5", "progress=false"]   # = scale=smoke's Π_h


@dataclass
class Case:
    name: str
    stage: str
    kind: str                      # the class of bad input
    args: Callable | list = field(default_factory=list)
    expect: str = "error"          # error | handled | either (error or handled) | stopped (exit status, names)
    names: tuple = ()              # what a clear error must mention
    check: Callable | None = None  # (work, process) -> (ok, why) for expect=handled
    setup: Callable | None = None
    after: Callable | None = None  # (work) -> (ok, why): e.g. the run's record left untouched
    base: str = "synthetic"
    command: Callable | None = None  # (work) -> CompletedProcess: a command run its own way (signals, a full disk)
    status: int = 130              # expect=stopped: the exit status (128 + the signal: SIGINT 130, SIGTERM 143)


class Work:
    """The work folder: a small synthetic data set, its stage-1/2 artifacts, a finished smoke run."""

    def __init__(self, folder: Path, run: Callable):
        self.folder, self.run = folder, run
        self.data, self.art, self.base_run = folder / "data", folder / "art", folder / "runs" / "base"
        self.state: dict = {}

    def common(self, stage: str, base: str, artifacts: Path | None = None) -> list[str]:
        art = [f"artifacts_dir={artifacts or self.art}"]
        if base == "bare":
            return []
        if base == "dexycb":   # its own cache: the synthetic fixtures' folder keeps one key per stage
            return [f"artifacts_dir={artifacts or self.folder / 'art_dexycb'}"]
        data = art + [f"source.root={self.data}", *SMALL_DATA]
        return data + ({"data": [], "predictor": SMOKE_PREDICTOR + ["device=cpu"],
                        "run": ["scale=smoke", "device=cpu"]}[stage])

    def args(self, case: Case) -> list[str]:
        extra = case.args(self) if callable(case.args) else list(case.args)
        mine = {a.split("=", 1)[0] for a in extra}
        out = [a for a in self.common(case.stage, case.base) if a.split("=", 1)[0] not in mine] + extra
        if case.stage != "play" and not any(a.startswith("hydra.run.dir=") for a in out):   # play writes none
            sub = "runs" if case.stage == "run" else "hydra"
            slug = "".join(ch if ch.isalnum() else "_" for ch in case.name)   # no '=' in an override's value
            out.append(f"hydra.run.dir={self.folder / sub / slug}")
        return out

    def prepare(self) -> None:
        """Stages 1-2 and a 2-iteration smoke run (model_0.pt, model_1.pt, run.mcap) in base_run."""
        p = self.run("run", self.common("run", "synthetic") + [f"hydra.run.dir={self.base_run}"])
        if p.returncode != 0:
            raise SystemExit(f"fixture run failed:\n{p.stderr[-3000:]}")
        (self.folder / "a_file").write_text("a file, not a folder\n")
        found = {s: sorted((self.art / s).glob(f"*/{s}.mcap")) for s in ("human_motion", "predictor")}
        if [len(v) for v in found.values()] != [1, 1]:
            raise SystemExit(f"fixture: expected one artifact per stage in {self.art}, found {found}")

    # -- helpers for the cases ---------------------------------------------------------------
    def dataset(self) -> Path:
        return next(p.parent for p in self.data.rglob("ground_truth.npz"))

    def copy_dataset(self, name: str) -> Path:
        dst = self.folder / "dex" / name
        if not dst.exists():
            shutil.copytree(self.dataset(), dst)
        return dst

    def copy_art(self, name: str) -> Path:
        dst = self.folder / f"art_{name}"
        if not dst.exists():
            shutil.copytree(self.art, dst)
        return dst

    def copy_run(self, name: str, finished: bool = False) -> Path:
        dst = self.folder / "runs" / name
        if not dst.exists():
            shutil.copytree(self.base_run, dst)
        if not finished:
            (dst / "run.mcap").unlink(missing_ok=True)
        return dst

    def one(self, folder: Path, pattern: str) -> Path:
        return sorted(folder.rglob(pattern))[0]


def garble(path: Path) -> None:
    path.write_bytes(b"not a checkpoint" * 64)


def truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def flip_middle(path: Path) -> None:
    """Corrupt a run of bytes in the middle (framing and summary intact)."""
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 64] = bytes(255 - b for b in data[mid:mid + 64])
    path.write_bytes(bytes(data))


def in_output(*needles: str) -> Callable:
    def check(work, p):
        out = p.stdout + p.stderr
        missing = [n for n in needles if n not in out]
        return (not missing, "printed: " + ", ".join(needles) if not missing else f"missing: {missing}")
    return check


def _dataset_with(work: Work, name: str, file: str, key: str, index: tuple, value: float) -> Path:
    """A copy of the DexYCB fixture whose ``file`` has ``value`` written into ``key[index]``."""
    root = work.copy_dataset(name)
    path = work.one(root, file)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays[key] = arrays[key].copy()
    arrays[key][index] = value
    np.savez(path, **arrays)
    return root


def _labels_with_nan(work: Work, name: str) -> Path:
    return _dataset_with(work, name, "labels_000003.npz", "joint_3d", (0, 4, 1), np.nan)


def _pose_with_nan(work: Work) -> Path:
    return _dataset_with(work, "nan_pose", "pose.npz", "pose_y", (2, 0, 5), np.inf)


def _hydra_record(folder: Path) -> dict:
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted((folder / ".hydra").iterdir())}


def _record_unchanged(work: Work) -> tuple[bool, str]:
    same = _hydra_record(work.base_run) == work.state["record"]
    return same, "run's .hydra record unchanged" if same else "the refused relaunch rewrote .hydra/"


def _remember_record(work: Work) -> None:
    work.state["record"] = _hydra_record(work.base_run)


def _digest(path: Path) -> str:
    from trackrl_core.artifacts import Artifact

    return Artifact(path).digest


def _rebuild_same_digest(work: Work, p) -> tuple[bool, str]:
    art = work.folder / "art_det"
    now = _digest(work.one(art, "human_motion.mcap"))
    if now != work.state["digest"]:
        return False, f"identical rebuild changed the digest {work.state['digest'][:12]} -> {now[:12]}"
    q = work.run("predictor", work.common("predictor", "synthetic", art) +
                 [f"hydra.run.dir={work.folder / 'hydra' / 'det_stage2'}"])
    hit = "cache hit: predictor" in q.stdout + q.stderr
    return hit, "same digest, stage 2 a cache hit" if hit else "same digest, but stage 2 retrained"


def _setup_det(work: Work) -> None:
    work.state["digest"] = _digest(work.one(work.copy_art("det"), "human_motion.mcap"))


def _setup_dex_changed(work: Work) -> None:
    root = work.copy_dataset("changed")
    art = work.folder / "art_dex"
    p = work.run("data", [f"artifacts_dir={art}", "source=dexycb", f"source.root={root}",
                          f"hydra.run.dir={work.folder / 'hydra' / 'dex_first'}"])
    assert p.returncode == 0, p.stderr[-2000:]
    work.state["dex_digest"] = _digest(work.one(art, "human_motion.mcap"))
    lab = work.one(root, "labels_000002.npz")
    with np.load(lab) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["joint_3d"] = arrays["joint_3d"] + np.float32(0.01)   # a corrected label file
    np.savez(lab, **arrays)


def _dex_rebuilt(work: Work, p) -> tuple[bool, str]:
    out = p.stdout + p.stderr
    digests = {_digest(f) for f in (work.folder / "art_dex").rglob("human_motion.mcap")}
    ok = "wrote human_motion" in out and "cache hit" not in out and len(digests) == 2
    return ok, "changed input file: rebuilt, new digest" if ok else "changed input file: stale cache hit"


def _setup_stage2_checkpoint(work: Work, name: str, which: str) -> None:
    art = work.folder / f"art_{name}"
    shutil.copytree(work.art / "human_motion", art / "human_motion")
    p = work.run("predictor", work.common("predictor", "synthetic", art) +
                 ["predictor.train.seed=7", "predictor.train.checkpoint_every=1",
                  f"hydra.run.dir={work.folder / 'hydra' / (name + '_first')}"])
    assert p.returncode == 0, p.stderr[-2000:]
    key = work.one(art, "predictor.mcap").parent
    (key / "predictor.mcap").unlink()           # as if killed before writing the artifact
    for f in ([key / "checkpoint.pt"] if which == "newest" else sorted(key.glob("checkpoint*.pt"))):
        garble(f)


def _stage2_args(name):
    return lambda w: [f"artifacts_dir={w.folder / ('art_' + name)}", "predictor.train.seed=7",
                      "predictor.train.checkpoint_every=1"]


R, P, D = "run", "predictor", "data"
T, N, K, S, C, L = "type/range", "non-finite", "checkpoint", "resume", "caching", "late check"
CASES = [
    # values not type- or range-checked (stage 3, stage 2, stage 1)
    Case("num_envs=abc", R, T, ["num_envs=abc"], names=("num_envs", "abc")),
    Case("seed=abc", R, T, ["seed=abc"], names=("seed",)),
    Case("num_envs=2.5", R, T, ["num_envs=2.5"], names=("num_envs",)),
    Case("episode_length=0", R, T, ["episode_length=0"], names=("episode_length",)),
    Case("num_steps_per_env=0", R, T, ["agent.num_steps_per_env=0"], names=("agent.num_steps_per_env",)),
    Case("max_iterations=-3", R, T, ["agent.max_iterations=-3"], names=("agent.max_iterations",)),
    Case("learning_rate<0", R, T, ["agent.algorithm.learning_rate=-0.001"], names=("learning_rate",)),
    Case("gamma=1.5", R, T, ["agent.algorithm.gamma=1.5"], names=("gamma",)),
    Case("max_minutes=-1", R, T, ["agent.max_minutes=-1"], names=("max_minutes",)),
    Case("reward.scale=abc", R, T, ["reward.scale=abc"], names=("reward.scale",)),
    Case("track weight<0", R, T, ["reward.terms.track.weight=-5"], names=("reward.terms.track.weight",)),
    Case("track norm=l3", R, T, ["reward.terms.track.params.norm=l3"], names=("norm",)),
    Case("task.num_points=0", R, T, ["task.num_points=0"], names=("task.num_points",)),
    Case("sim.dt=0", R, T, ["sim.dt=0"], names=("sim.dt",)),
    Case("sim.solver=pgs", R, T, ["sim.solver=pgs"], names=("sim.solver",)),
    Case("sim.gravity 2 values", R, T, ["sim.gravity=[0,-9.81]"], names=("sim.gravity",)),
    Case("device=tpu", R, T, ["device=tpu"], names=("device",)),
    Case("eval.worlds>num_envs", R, T, ["eval.worlds=100"], names=("eval.worlds",)),
    Case("resume=maybe", R, T, ["resume=maybe"], names=("resume",)),
    Case("robot=foo", R, T, ["robot=foo"], names=("robot", "foo")),
    Case("task=nope", R, T, ["task=nope"], names=("task", "nope")),
    Case("unknown key", R, T, ["agent.num_step_per_env=4"], names=("num_step_per_env",)),
    Case("robot=custom no mjcf", R, T, ["robot=custom"], names=("robot.mjcf",)),
    Case("robot.mjcf missing file", R, T, ["robot=custom", "robot.mjcf=/nonexistent/robot.xml"],
         names=("robot.mjcf",)),
    Case("predictor batch_size=0", P, T, ["predictor.train.batch_size=0"], names=("predictor.train.batch_size",)),
    Case("predictor lr<0", P, T, ["predictor.train.lr=-1e-3"], names=("predictor.train.lr",)),
    Case("predictor epochs=abc", P, T, ["predictor.train.epochs=abc"], names=("predictor.train.epochs",)),
    Case("predictor heads vs hidden", P, T, ["predictor.model.heads=3"], names=("predictor.model.hidden",)),
    Case("predictor loss=huber", P, T, ["predictor.train.loss=huber"], names=("predictor.train.loss",)),
    Case("stage3 predictor batch=0", R, T, ["predictor.train.batch_size=0"], names=("predictor.train.batch_size",)),
    Case("preprocess.fps=0", D, T, ["preprocess.fps=0"], names=("preprocess.fps",)),
    Case("val_fraction=1.5", D, T, ["preprocess.split.val_fraction=1.5"], names=("val_fraction",)),
    Case("left_fraction=abc", D, T, ["source.generator.left_fraction=abc"], names=("left_fraction",)),
    # non-finite values
    Case("track weight=nan", R, N, ["reward.terms.track.weight=nan"], names=("reward.terms.track.weight",)),
    Case("energy weight=inf", R, N, ["reward.terms.energy_arm.weight=inf"], names=("energy_arm.weight",)),
    Case("arm_speed=inf", R, N, ["robot.arm_speed=inf"], names=("robot.arm_speed",)),
    Case("input_noise=nan", P, N, ["predictor.train.input_noise=nan"], names=("input_noise",)),
    Case("dexycb NaN joints", D, N, lambda w: ["source=dexycb", f"source.root={_labels_with_nan(w, 'nan')}"],
         expect="handled", check=in_output("non-finite joints", "sequences skipped"), base="dexycb"),
    Case("dexycb NaN joints strict", D, N, lambda w: ["source=dexycb", f"source.root={_labels_with_nan(w, 'nan')}",
                                                       "strict=true"], names=("NaN",), base="dexycb"),
    Case("dexycb inf pose", D, N, lambda w: ["source=dexycb", f"source.root={_pose_with_nan(w)}"],
         expect="handled", check=in_output("non-finite poses"), base="dexycb"),
    # checkpoints
    Case("stage3 corrupt newest ckpt", R, K, lambda w: [f"hydra.run.dir={w.copy_run('ckpt_garbled')}"],
         expect="handled", setup=lambda w: garble(w.copy_run("ckpt_garbled") / "model_1.pt"),
         check=in_output("skipping unreadable checkpoint", "model_1.pt", "resumed"), base="bare"),
    Case("stage3 truncated newest ckpt", R, K, lambda w: [f"hydra.run.dir={w.copy_run('ckpt_cut')}"],
         expect="handled", setup=lambda w: truncate(w.copy_run("ckpt_cut") / "model_1.pt"),
         check=in_output("skipping unreadable checkpoint", "resumed"), base="bare"),
    Case("stage3 all ckpts corrupt", R, K, lambda w: [f"hydra.run.dir={w.copy_run('ckpt_all')}"],
         setup=lambda w: [garble(p) for p in w.copy_run("ckpt_all").glob("model_*.pt")],
         names=("none of its checkpoints loads",), base="bare"),
    Case("stage2 corrupt checkpoint.pt", P, K, _stage2_args("ck2"), expect="handled",
         setup=lambda w: _setup_stage2_checkpoint(w, "ck2", "newest"),
         check=in_output("skipping unreadable checkpoint", "checkpoint.prev.pt", "wrote predictor")),
    Case("stage2 all checkpoints corrupt", P, K, _stage2_args("ck2all"), expect="handled",
         setup=lambda w: _setup_stage2_checkpoint(w, "ck2all", "all"),
         check=in_output("skipping unreadable checkpoint", "wrote predictor")),
    # resume
    Case("resume as README says", R, S, lambda w: [f"hydra.run.dir={w.base_run}"], expect="handled",
         check=in_output("saved config is restored", "nothing to train"), base="bare"),
    Case("resume, conflicting overrides", R, S, lambda w: [f"hydra.run.dir={w.base_run}", "num_envs=8",
                                                           "agent.max_iterations=5"],
         names=("num_envs", "agent.max_iterations", "refused"), setup=_remember_record, after=_record_unchanged,
         base="bare"),
    Case("resume, bad value", R, S, lambda w: [f"hydra.run.dir={w.base_run}", "resume=true", "num_envs=abc"],
         names=("num_envs",), setup=_remember_record, after=_record_unchanged, base="bare"),
    # caching
    Case("identical stage-1 rebuild", D, C, lambda w: [f"artifacts_dir={w.folder / 'art_det'}", "force=true"],
         expect="handled", setup=_setup_det, check=_rebuild_same_digest),
    Case("dexycb input file changed", D, C, lambda w: ["source=dexycb", f"source.root={w.folder / 'dex' / 'changed'}",
                                                       f"artifacts_dir={w.folder / 'art_dex'}"],
         expect="handled", setup=_setup_dex_changed, check=_dex_rebuilt, base="dexycb"),
    Case("stage1 cache corrupt middle", D, C, lambda w: [f"artifacts_dir={w.folder / 'art_mid1'}"], expect="handled",
         setup=lambda w: flip_middle(w.one(w.copy_art("mid1"), "human_motion.mcap")),
         check=in_output("unusable, recomputing", "wrote human_motion")),
    Case("stage2 cache corrupt middle", P, C, lambda w: [f"artifacts_dir={w.folder / 'art_mid2'}"], expect="handled",
         setup=lambda w: flip_middle(w.one(w.copy_art("mid2"), "predictor.mcap")),
         check=in_output("unusable, recomputing", "wrote predictor")),
    Case("stage1 cache truncated", D, C, lambda w: [f"artifacts_dir={w.folder / 'art_cut1'}"], expect="handled",
         setup=lambda w: truncate(w.one(w.copy_art("cut1"), "human_motion.mcap")),
         check=in_output("unusable, recomputing", "wrote human_motion")),
    Case("truncated predictor artifact", R, C,
         lambda w: [f"reward.commands.pi_h.artifact={w.folder / 'cut_predictor.mcap'}"],
         setup=lambda w: (shutil.copy(w.one(w.art, "predictor.mcap"), w.folder / "cut_predictor.mcap"),
                          truncate(w.folder / "cut_predictor.mcap")), names=("truncated",)),
    Case("missing predictor artifact", R, C, ["reward.commands.pi_h.artifact=/nonexistent/p.mcap"],
         names=("reward.commands.pi_h.artifact", "no such file")),
    # late checks: refused before any work
    Case("unwritable artifacts_dir (run)", R, L, lambda w: [f"artifacts_dir={w.folder / 'a_file' / 'art'}"],
         names=("artifacts_dir",)),
    Case("unwritable artifacts_dir (data)", D, L, lambda w: [f"artifacts_dir={w.folder / 'a_file' / 'art'}"],
         names=("artifacts_dir",)),
    Case("unwritable hydra.run.dir", R, L, lambda w: [f"hydra.run.dir={w.folder / 'a_file' / 'run'}"],
         names=("hydra.run.dir",)),
    Case("predictor vocab != task", R, L, ["predictor.model.vocab=10"], names=("predictor.model.vocab",)),
    Case("predictor cloud != task", R, L, ["predictor.model.num_points=50"], names=("predictor.model.num_points",)),
    Case("hidden_dims=[]", R, "other", ["agent.actor.hidden_dims=[]"], names=("agent.actor.hidden_dims",)),
    Case("activation=foo", R, "other", ["agent.actor.activation=foo"], names=("agent.actor.activation",)),
    Case("algorithm class unknown", R, "other", ["agent.algorithm.class_name=nope:X"], names=("class_name",)),
    Case("reward term func unknown", R, "other", ["reward.terms.energy_arm.func=envs.rewards:nope"],
         names=("energy_arm.func",)),
    Case("obs group unknown", R, "other", ["agent.obs_groups.actor=[nope]"], names=("nope",)),
    Case("actor cloud != task", R, "other", ["agent.actor.num_points=50"], names=("agent.actor.num_points",)),
    Case("predictor objects < task", R, L, ["task=grasp_lift_clutter", "predictor.model.max_objects=1"],
         names=("predictor.model.max_objects",)),
    Case("spawn_low > spawn_high", R, "other", ["task.spawn_low=[0.2,0.2]"], names=("task.spawn_low",)),
    Case("unknown object", R, "other", ["task.objects=[nope]"], names=("nope",)),
    Case("dexycb root missing", D, "other", ["source=dexycb", "source.root=/nonexistent/dex-ycb"],
         names=("does not exist",), base="dexycb"),
    Case("dexycb root unset", D, "other", ["source=dexycb", "source.root=null"], names=("source.root",),
         base="dexycb"),
]


# the commands the cases run (a subprocess each, as a user would type them)
ROOT = Path(__file__).resolve().parents[1]
MODULES = {"data": "data_pipeline", "predictor": "predictor.train", "run": "trackrl.run",
           "play": "trackrl.play", "retarget": "trackrl.retarget", "report": "trackrl.report"}


def run_command(stage: str, args: list[str], timeout: int = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT), "HYDRA_FULL_ERROR": "0"}
    return subprocess.run([sys.executable, "-m", MODULES[stage], *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)
