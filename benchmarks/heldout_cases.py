"""The held-out section of ``benchmarks/bad_inputs.py`` (``--heldout``): bad values and bad files.

Written after the fixes of issue 32, as a new user would try the commands, with other keys, values
and commands than :mod:`benchmarks.bad_input_cases` and :mod:`benchmarks.fault_cases`: the lead-in
and far-guidance keys of stage 2, the speed options (their ``auto`` values, ``pi_h_*``), task, robot,
agent and render keys, ``trackrl.play`` / ``report`` / ``retarget`` / ``mcap_check`` on bad
arguments, and malformed files (a wrong stage's artifact or checkpoint where another is expected,
truncated or garbled artifacts, empty files, folders where files are expected).

``expect="either"``: a clear error naming ``names`` or exit 0 with ``check`` holding (e.g. a note
that a CPU run does not do what a CUDA-only option asks). The faults of a run (signals, relaunches,
multirun, read-only folders, paths with spaces, env vars) are in :mod:`benchmarks.heldout_faults`.
Every refusal of these sections must leave the work folder as it found it (checked by the harness).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from bad_input_cases import Case, Work, flip_middle, garble, in_output, truncate
from fault_cases import ENV, ROOT

R, P, D, V, K, F = "run", "predictor", "data", "value", "command", "file"


def _py(module: str, args):
    """A command outside Hydra's override style (``trackrl.report``, ``trackrl.mcap_check``)."""
    def command(w: Work):
        return subprocess.run([sys.executable, "-m", module, *args(w)], cwd=ROOT, env=ENV, capture_output=True,
                              text=True, timeout=300)
    return command


def _copy(w: Work, src: Path, name: str) -> Path:
    dst = w.folder / "files" / name
    if not dst.exists():
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(src, dst)
    return dst


def _stage_file(stage: str, name: str, spoil=None):
    """A copy of the fixtures' ``<stage>.mcap`` (spoilt by ``spoil``) under files/<name>."""
    def make(w: Work) -> Path:
        dst = w.folder / "files" / name
        if not dst.exists():
            _copy(w, w.one(w.art, f"{stage}.mcap"), name)
            if spoil:
                spoil(dst)
        return dst
    return make


def _empty(w: Work) -> Path:
    p = w.folder / "files" / "empty.mcap"
    if not p.exists():
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"")
    return p


def _hydra_only(w: Work) -> Path:
    """A run folder with its saved config and no checkpoint (a run refused after Hydra wrote it, kept)."""
    dst = w.folder / "runs" / "hydra_only"
    if not dst.exists():
        dst.mkdir(parents=True)
        shutil.copytree(w.base_run / ".hydra", dst / ".hydra")
    return dst


def _wrong_stage_ckpt(w: Work) -> None:
    """A stopped run whose newest model_1.pt is in fact stage 2's checkpoint.pt (a copy gone wrong)."""
    folder = w.copy_run("wrong_ckpt")
    shutil.copy(w.one(w.art, "checkpoint.pt"), folder / "model_1.pt")


def _bad_yaml(w: Work) -> None:
    folder = w.copy_run("bad_yaml")
    (folder / ".hydra" / "config.yaml").write_text("num_envs: [unclosed\n  agent: {\n")


def _no_overrides(w: Work) -> None:
    (w.copy_run("no_overrides") / ".hydra" / "overrides.yaml").unlink(missing_ok=True)


def _cut_report_sweep(w: Work) -> Path:
    sweep = w.folder / "cut_sweep"
    if not (sweep / "0-run").exists():
        shutil.copytree(w.base_run, sweep / "0-run")
        shutil.copytree(w.base_run, sweep / "1-run")
        truncate(sweep / "1-run" / "run.mcap")
    return sweep


def _cut_stage1(name: str):
    def setup(w: Work) -> None:
        art = w.folder / f"art_{name}"
        if not art.exists():
            shutil.copytree(w.art / "human_motion", art / "human_motion")
            truncate(w.one(art, "human_motion.mcap"))
    return setup


def _pi_h(make):
    return lambda w: [f"reward.commands.pi_h.artifact={make(w)}"]


def _play(*extra, run=None):
    return lambda w: [f"run={run(w) if run else w.base_run}", *[e(w) if callable(e) else e for e in extra]]


LI, GF = "predictor.train.lead_in", "predictor.eval.guidance_far"
HELDOUT_VALUES = [
    # stage 2's lead-in and far-guidance keys
    Case("lead_in.copies=-1", P, V, [f"{LI}.copies=-1"], names=(f"{LI}.copies",)),
    Case("lead_in.distance_m reversed", P, V, [f"{LI}.distance_m=[0.6,0.1]"], names=(f"{LI}.distance_m",)),
    Case("lead_in.distance_m one value", P, V, [f"{LI}.distance_m=[0.3]"], names=(f"{LI}.distance_m",)),
    Case("lead_in.retreat_fraction=1.5", P, V, [f"{LI}.retreat_fraction=1.5"], names=(f"{LI}.retreat_fraction",)),
    Case("lead_in.speed_mps from 0", P, V, [f"{LI}.speed_mps=[0,0.5]"], names=(f"{LI}.speed_mps",)),
    Case("lead_in.pause_steps=[0,2.5]", P, V, [f"{LI}.pause_steps=[0,2.5]"], names=(f"{LI}.pause_steps",)),
    Case("lead_in.lift_mm=nan", P, V, [f"{LI}.lift_mm=nan"], names=(f"{LI}.lift_mm",)),
    Case("guidance_far.distances_m=[]", P, V, [f"{GF}.distances_m=[]"], names=(f"{GF}.distances_m",)),
    Case("guidance_far.rollouts=0", P, V, [f"{GF}.rollouts=0"], names=(f"{GF}.rollouts",)),
    Case("guidance_far.robot_shape 1 row", P, V, [f"{GF}.robot_shape=[[0,0,0]]"], names=(f"{GF}.robot_shape",)),
    Case("guidance_far.robot_shape 2-D rows", P, V, [f"{GF}.robot_shape=[[0,0],[0,0],[0,0],[0,0],[0,0]]"],
         names=(f"{GF}.robot_shape",)),
    Case("guidance_far.away_speed<0", P, V, [f"{GF}.away_speed=-0.1"], names=(f"{GF}.away_speed",)),
    Case("stage 2 device=cuda:3", P, V, ["device=cuda:3"], names=("device", "cuda")),
    # stage 3's speed options
    Case("speed.pi_h_decoder=rings", R, V, ["speed.pi_h_decoder=rings"], names=("speed.pi_h_decoder", "rings")),
    Case("speed.pi_h_graph=maybe", R, V, ["speed.pi_h_graph=maybe"], names=("speed.pi_h_graph",)),
    Case("speed.pi_h_attention=flash", R, V, ["speed.pi_h_attention=flash"], names=("speed.pi_h_attention",)),
    Case("speed.pi_h_compile=fast", R, V, ["speed.pi_h_compile=fast"], names=("speed.pi_h_compile",)),
    Case("speed.compile=yes", R, V, ["speed.compile=yes"], names=("speed.compile",)),
    Case("speed.fused_adam=2", R, V, ["speed.fused_adam=2"], names=("speed.fused_adam",)),
    Case("speed.pool_first=sometimes", R, V, ["speed.pool_first=sometimes"], names=("speed.pool_first",)),
    Case("speed.per_step_checks=1.5", R, V, ["speed.per_step_checks=1.5"], names=("speed.per_step_checks",)),
    Case("speed.pi_h_prefetch on CPU", R, V, ["speed.pi_h_prefetch=true"], expect="either",
         names=("pi_h_prefetch",), check=in_output("pi_h_prefetch")),
    Case("+speed.pi_h_decoderr=ring", R, V, ["+speed.pi_h_decoderr=ring"], names=("pi_h_decoderr",)),
    # task, robot, agent, render, run keys
    Case("task.hold_seconds=0", R, V, ["task.hold_seconds=0"], names=("task.hold_seconds",)),
    Case("task.table_half [0.5,0]", R, V, ["task.table_half=[0.5,0]"], names=("task.table_half",)),
    Case("task.randomize.mass_scale [2,1]", R, V, ["+task.randomize.mass_scale=[2,1]"],
         names=("task.randomize.mass_scale",)),
    Case("task.cloud_seed=-1", R, V, ["task.cloud_seed=-1"], names=("task.cloud_seed",)),
    Case("robot.max_lr=0", R, V, ["robot.max_lr=0"], names=("robot.max_lr",)),
    Case("robot=svh palm_body unknown", R, V, ["robot=svh", "robot.palm_body=no_such_body"],
         names=("no_such_body",)),
    Case("robot.keypoints 2 entries", R, V, ["robot.keypoints=[a,b]"], names=("robot.keypoints",)),
    Case("agent.save_interval=0", R, V, ["agent.save_interval=0"], names=("agent.save_interval",)),
    Case("agent.minibatch_size=0", R, V, ["agent.minibatch_size=0"], names=("agent.minibatch_size",)),
    Case("init_std=0", R, V, ["agent.actor.distribution_cfg.init_std=0"], names=("init_std",)),
    Case("std_type=exp", R, V, ["agent.actor.distribution_cfg.std_type=exp"], names=("std_type",)),
    Case("agent.logger=wandbb", R, V, ["agent.logger=wandbb"], names=("agent.logger", "wandbb")),
    Case("eval.steps=-1", R, V, ["eval.steps=-1"], names=("eval.steps",)),
    Case("video_interval=0", R, V, ["video_interval=0"], names=("video_interval",)),
    Case("render.width=8", R, V, ["render.width=8"], names=("render.width",)),
    Case("render.world beyond num_envs", R, V, ["video=true", "render.world=9"], names=("render.world",)),
    Case("seed=-1", R, V, ["seed=-1"], names=("seed",)),
    Case("stage 3 device=cuda:0 w/o CUDA", R, V, ["device=cuda:0"], names=("device", "cuda")),
    Case("pi_h.dtype=float16", R, V, ["reward.commands.pi_h.dtype=float16"], names=("dtype", "float16")),
    # stage 1
    Case("preprocess.min_frames=1", D, V, ["preprocess.min_frames=1"], names=("preprocess.min_frames",)),
    Case("generator.object_ids=[22]", D, V, ["source.generator.object_ids=[22]"], names=("object_ids",)),
    Case("generator.max_distractors=4", D, V, ["source.generator.max_distractors=4"], names=("max_distractors",)),
    Case("source=nope", D, V, ["source=nope"], names=("source", "nope")),
]

HELDOUT_COMMANDS = [
    Case("play run= missing folder", "play", K, ["run=/nonexistent/run"], names=("/nonexistent/run",), base="bare"),
    Case("play run= a file", "play", K, lambda w: [f"run={w.folder / 'a_file'}"], names=("a_file",), base="bare"),
    Case("play without run=", "play", K, [], names=("run",), base="bare"),
    Case("play run with no checkpoint", "play", K, _play(run=_hydra_only), names=("hydra_only", "model_"),
         base="bare"),
    Case("play checkpoint=model_99.pt", "play", K, _play("checkpoint=model_99.pt"), names=("model_99.pt",),
         base="bare"),
    Case("play num_envs=0", "play", K, _play("num_envs=0"), names=("num_envs",), base="bare"),
    Case("play world_spacing=nan", "play", K, _play("world_spacing=nan"), names=("world_spacing",), base="bare"),
    Case("play device=cuda w/o CUDA", "play", K, _play("device=cuda"), names=("device", "cuda"), base="bare"),
    Case("play stage-2 checkpoint", "play", K, _play(lambda w: f"checkpoint={w.one(w.art, 'checkpoint.pt')}"),
         names=("checkpoint.pt",), base="bare"),
    Case("play checkpoint= an mcap", "play", K, _play(lambda w: f"checkpoint={w.one(w.art, 'human_motion.mcap')}"),
         names=("human_motion.mcap",), base="bare"),
    Case("report missing folder", "report", K, command=_py("trackrl.report", lambda w: ["/nonexistent/sweep"]),
         names=("/nonexistent/sweep",)),
    Case("report on a file", "report", K, command=_py("trackrl.report", lambda w: [str(w.folder / "a_file")]),
         names=("a_file",)),
    Case("report --last=2", "report", K, command=_py("trackrl.report", lambda w: [str(w.folder / "runs"),
                                                                                  "--last", "2"]),
         names=("--last",)),
    Case("report --last=nan", "report", K, command=_py("trackrl.report", lambda w: [str(w.folder / "runs"),
                                                                                    "--last", "nan"]),
         names=("--last",)),
    Case("report, one run.mcap truncated", "report", K, expect="handled",
         command=_py("trackrl.report", lambda w: [str(_cut_report_sweep(w)), "--out", str(w.folder / "rep_cut")]),
         check=in_output("FAILED", "1-run")),
    Case("retarget robot=nope", "retarget", K, lambda w: [f"artifacts_dir={w.art}", "robot=nope"],
         names=("robot", "nope"), base="bare"),
    Case("retarget ik.lr=0", "retarget", K, lambda w: [f"artifacts_dir={w.art}", "ik.lr=0"], names=("ik.lr",),
         base="bare"),
    Case("retarget ik.chunk_frames=abc", "retarget", K, lambda w: [f"artifacts_dir={w.art}", "ik.chunk_frames=abc"],
         names=("ik.chunk_frames",), base="bare"),
    Case("mcap_check missing file", "mcap_check", K, command=_py("trackrl.mcap_check", lambda w: ["/nonexistent.mcap"]),
         names=("/nonexistent.mcap",)),
    Case("mcap_check a checkpoint", "mcap_check", K,
         command=_py("trackrl.mcap_check", lambda w: [str(w.base_run / "model_1.pt")]), names=("model_1.pt",)),
    Case("mcap_check an empty file", "mcap_check", K, command=_py("trackrl.mcap_check", lambda w: [str(_empty(w))]),
         setup=_empty, names=("empty.mcap",)),
    Case("mcap_check a folder", "mcap_check", K, command=_py("trackrl.mcap_check", lambda w: [str(w.base_run)]),
         names=(str("base"),)),
    Case("mcap_check truncated predictor", "mcap_check", K,
         command=_py("trackrl.mcap_check", lambda w: [str(_stage_file("predictor", "cut_p.mcap", truncate)(w))]),
         setup=_stage_file("predictor", "cut_p.mcap", truncate), names=("cut_p.mcap",)),
]

HELDOUT_FILES = [
    Case("pi_h.artifact a stage-1 file", R, F, _pi_h(lambda w: w.one(w.art, "human_motion.mcap")),
         names=("human_motion.mcap", "predictor")),
    Case("pi_h.artifact flipped middle", R, F, _pi_h(_stage_file("predictor", "flip_p.mcap", flip_middle)),
         names=("flip_p.mcap",)),
    Case("pi_h.artifact empty file", R, F, _pi_h(_empty), names=("empty.mcap",)),
    Case("pi_h.artifact a folder", R, F, _pi_h(lambda w: w.art), names=("pi_h.artifact",)),
    Case("pi_h.artifact garbled", R, F, _pi_h(_stage_file("predictor", "garbled_p.mcap", garble)),
         names=("garbled_p.mcap",)),
    Case("stage-2 checkpoint as model_1.pt", R, F, lambda w: [f"hydra.run.dir={w.folder / 'runs' / 'wrong_ckpt'}"],
         expect="handled", setup=_wrong_stage_ckpt, check=in_output("model_1.pt", "resumed"), base="bare"),
    Case("saved config.yaml not YAML", R, F, lambda w: [f"hydra.run.dir={w.folder / 'runs' / 'bad_yaml'}"],
         setup=_bad_yaml, names=("config.yaml",), base="bare"),
    Case("saved overrides.yaml missing", R, F, lambda w: [f"hydra.run.dir={w.folder / 'runs' / 'no_overrides'}"],
         expect="either", setup=_no_overrides, names=("overrides.yaml",), check=in_output("resumed"), base="bare"),
    Case("stage 2 on a truncated stage 1", P, F, lambda w: [f"artifacts_dir={w.folder / 'art_cut_h'}"],
         expect="handled", setup=_cut_stage1("cut_h"), check=in_output("unusable, recomputing", "wrote predictor")),
    Case("retarget on a truncated stage 1", "retarget", F, lambda w: [f"artifacts_dir={w.folder / 'art_cut_r'}",
                                                                     f"source.root={w.data}",
                                                                     "source.generator.num_sequences=8",
                                                                     "source.generator.num_subjects=2"],
         expect="handled", setup=_cut_stage1("cut_r"), check=in_output("unusable, recomputing"), base="bare"),
]
