"""Watching a policy: trackrl.play (mp4, play.mcap), training videos, replay of the recorded rollout,
ONNX metadata, and the structural check of every MCAP file the project writes.

One small run (tests/test_run.py's sizes, reward=ours, 2 iterations with a video every iteration)
and one 20-step play of it, both on CPU at 64 x 48 pixels.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from runners.play import play
from runners.train import train
from tests.test_run import SMALL_PREDICTOR, SMALL_RUN
from trackrl_core.artifacts import Artifact
from trackrl_core.errors import ArtifactError, ConfigError
from trackrl.mcap_check import check_mcap
from trackrl_core.stage import compose, to_dict

SMALL_VIDEO = ["render.width=64", "render.height=48", "render.tensorboard_width=32"]


@pytest.fixture(scope="module")
def run(human_motion_overrides, tmp_path_factory):
    overrides = human_motion_overrides + SMALL_PREDICTOR + SMALL_RUN + SMALL_VIDEO + [
        "agent.max_iterations=2", "video=true", "video_interval=1", "video_length=3", "eval.steps=4"]
    return train(compose("run", overrides), run_dir=tmp_path_factory.mktemp("run"))


@pytest.fixture(scope="module")
def played(run, tmp_path_factory):
    cfg = compose("play", [f"run={run.run_dir}", "steps=20", "num_envs=2", "worlds=2", "device=cpu", *SMALL_VIDEO])
    return play(cfg, out_dir=tmp_path_factory.mktemp("play"))


def decode(path):
    import av

    with av.open(str(path)) as container:
        return np.stack([f.to_ndarray(format="rgb24") for f in container.decode(video=0)])


def test_play_writes_a_20_frame_video_that_shows_the_scene(played):
    frames = decode(played.video)
    assert frames.shape == (20, 48, 64, 3)
    assert frames.std() > 10                                        # not one flat colour
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 0.5   # the robot moved


def test_the_frames_draw_fingertips_and_predictions_as_markers(played):
    from envs.video import render_frames

    cfg = to_dict(compose("play", SMALL_VIDEO))["render"]
    with_markers = render_frames(played.model, played.arrays, cfg).astype(int)
    cfg["markers"].update(fingertip_radius=0.0, prediction_radius=0.0)
    without = render_frames(played.model, played.arrays, cfg).astype(int)
    changed = np.abs(with_markers - without).sum(-1) > 30
    assert changed.any(axis=(1, 2)).all()                          # in every frame
    blue = with_markers[..., 2] - with_markers[..., 0] > 60         # kʳ's blue where pixels changed
    assert (changed & blue).any()


def test_replaying_the_recorded_qpos_reproduces_the_recorded_fingertips(played):
    from envs.replay import HostReplay

    a = played.arrays
    assert a["qpos"].shape[:2] == (20, 2) and a["object_pos"].shape[:3] == (20, 2, 1)
    replay = HostReplay(played.model, a["variant_geoms"])
    err = max(np.abs(replay.pose(a, t, w) is not None and
                     replay.keypoints(played.keypoint_sites, played.keypoint_weights) - a["fingertips"][t, w]).max()
              for t in range(20) for w in range(2))
    assert err < 1e-4                                              # metres: float32 state, float64 host FK
    # the object pose too: the slot body's COM from the replay is the recorded object position
    body = int(replay.model.geom_bodyid[a["variant_geoms"][0]])
    replay.pose(a, 7, 1)
    assert np.abs(replay.data.xipos[body] - a["object_pos"][7, 1, 0]).max() < 1e-4


def test_play_mcap_has_the_scene_of_the_real_robot(played):
    report = check_mcap(played.mcap)
    assert report["stage"] == "play" and report["channels"]["/eval/tf"] == 20
    art = Artifact(played.mcap, stage="play", schema_version=1)
    first = next(art.messages("/eval/model"))
    ids = {e.id for e in first.entities}
    assert {"world0/palm", "world1/palm", "world0/object_0", "world0"} <= ids     # robot, object, table
    palm = next(e for e in first.entities if e.id == "world0/palm")
    assert palm.frame_locked and palm.cubes                                      # the palm box
    obj = next(e for e in first.entities if e.id == "world0/object_0")
    assert obj.triangles and len(obj.triangles[0].indices) % 3 == 0              # the object's mesh
    tf = next(art.messages("/eval/tf"))
    frames = {t.child_frame_id: t for t in tf.transforms}
    assert frames["world1"].translation.y == pytest.approx(1.2)
    assert frames["world0/palm"].parent_frame_id == "world0"
    # every box geom of the model sits where MuJoCo has it: body transform x the cube's pose
    import mujoco

    from envs.replay import HostReplay

    replay = HostReplay(played.model, played.arrays["variant_geoms"])
    replay.pose(played.arrays, 0, 0)
    m, checked = replay.model, 0
    for ent in first.entities:
        if not ent.id.startswith("world0/") or not ent.cubes:
            continue
        body = m.body(ent.id.split("/", 1)[1]).id
        boxes = [g for g in range(m.body_geomadr[body], m.body_geomadr[body] + m.body_geomnum[body])
                 if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX and m.geom_rgba[g][3] > 0]
        tf = frames[ent.id]
        q = np.array([tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z])
        for cube, g in zip(ent.cubes, boxes):
            local, world = np.array([cube.pose.position.x, cube.pose.position.y, cube.pose.position.z]), np.zeros(3)
            mujoco.mju_rotVecQuat(world, local, q)
            world += [tf.translation.x, tf.translation.y, tf.translation.z]
            assert np.abs(world - replay.data.geom_xpos[g]).max() < 1e-5
            checked += 1
    assert checked >= 1
    summary = next(art.messages("/play/summary"))
    assert summary["steps"] == 20 and summary["from_reset"] and summary["pred_err_mm"] > 0


def test_training_videos_and_their_tensorboard_images(run):
    videos = sorted(p.name for p in (run.run_dir / "videos").glob("*.mp4"))
    assert videos == ["iter_0.mp4", "iter_1.mp4"]
    assert decode(run.run_dir / "videos" / "iter_1.mp4").shape == (3, 48, 64, 3)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run.run_dir), size_guidance={"images": 0})
    acc.Reload()
    images = acc.Images("Video/train")
    assert [i.step for i in images] == [0, 1] and images[0].encoded_image_string[:3] == b"GIF"


def test_run_mcap_eval_starts_from_a_reset_and_onnx_has_metadata(run):
    from runners.export import onnx_metadata

    art = Artifact(run.artifact, stage="run", schema_version=1)
    ev = art.arrays("eval.npz")
    assert ev["qpos"].shape[:2] == (4, 2) and ev["done"].shape == (4, 2)
    assert next(art.messages("/eval/summary"))["from_reset"] is True
    meta = onnx_metadata(run.onnx)
    layout = meta["observation_layout"]["policy"]
    assert [s["name"] for s in layout][:3] == ["joint_pos", "joint_vel", "prev_action"]
    n_q = len(meta["joint_names"])
    assert layout[1]["start"] == n_q and layout[-1]["start"] + layout[-1]["size"] == 2 * n_q + 23 + 7 + 15 + 22
    assert meta["action_scaling"]["arm"]["mode"] == "delta" and len(meta["actuator_names"]) == 23
    assert next(art.messages("/run/summary"))["videos"] == ["videos/iter_0.mp4", "videos/iter_1.mp4"]


def test_the_shipped_foxglove_layout_names_channels_the_files_have(run, played, human_motion_artifact):
    from pathlib import Path

    layout = json.loads((Path(__file__).parents[1] / "docs" / "foxglove_layout.json").read_text())
    three_d = layout["configById"]["3D!trackrl"]
    predictor = next(Artifact(run.artifact).messages("/run/summary"))["predictor_artifact"]
    written = set().union(*(Artifact(p).topics() for p in (played.mcap, run.artifact, predictor,
                                                             human_motion_artifact.path)))
    assert set(three_d["topics"]) <= written and three_d["followTf"] == "table"
    plotted = {p["value"].split(".")[0] for p in layout["configById"]["Plot!reward"]["paths"]}
    assert plotted <= written


def test_every_mcap_the_project_writes_passes_the_structural_check(run, human_motion_artifact):
    summary = next(Artifact(run.artifact).messages("/run/summary"))
    files = {"human_motion": human_motion_artifact.path, "predictor": summary["predictor_artifact"],
             "run": run.artifact}
    for stage, path in files.items():
        report = check_mcap(path)
        assert report["stage"] == stage and report["first_ns"] > 1.7e18           # wall clock, not 1970
    iterations = list(Artifact(run.artifact).messages("/train/iteration"))
    assert [r["iteration"] for r in iterations] == [0, 1] and iterations[1]["wall_time"] > iterations[0]["wall_time"]


def test_the_check_finds_what_is_wrong(tmp_path):
    from trackrl_core.artifacts import ArtifactWriter
    from trackrl_core.schemas import INT, obj

    with ArtifactWriter(tmp_path / "bad.mcap", stage="run", schema_version=1, config={}) as w:
        w.write("/train/iteration", {"iteration": "zero"}, schema=obj({"iteration": INT}), log_time_ns=5)
    with pytest.raises(ArtifactError) as e:
        check_mcap(tmp_path / "bad.mcap")
    msg = str(e.value)
    assert "not a wall-clock time" in msg and "does not fit its schema" in msg and "missing channel /run/summary" in msg
    with ArtifactWriter(tmp_path / "back.mcap", stage="demo", schema_version=1, config={}) as w:
        w.write("/x", {"i": 1}, schema=obj({"i": INT}))
        with pytest.raises(ArtifactError, match="log times must not decrease"):
            w.write("/x", {"i": 2}, schema=obj({"i": INT}), log_time_ns=1)
        with pytest.raises(ArtifactError, match="needs a schema that names its fields"):
            w.write("/y", {"i": 2}, schema={"type": "object"})


def test_play_refuses_bad_input_before_building_anything(run, tmp_path, monkeypatch):
    with pytest.raises(ConfigError, match="run=<run folder> is required"):
        play(compose("play", []))
    with pytest.raises(ConfigError, match="not a trackrl.run folder"):
        play(compose("play", [f"run={tmp_path}"]))
    with pytest.raises(ConfigError, match="checkpoint=model_99.pt: no such file"):
        play(compose("play", [f"run={run.run_dir}", "checkpoint=model_99.pt"]))
    with pytest.raises(ConfigError, match="render.world=3"):
        play(compose("play", [f"run={run.run_dir}", "render.world=3"]))
    with pytest.raises(ConfigError, match="invalid config: steps='abc': expected an integer >= 1"):
        play(compose("play", [f"run={run.run_dir}", "steps=abc"]))
    (tmp_path / "torn.pt").write_bytes(b"PK\x03\x04 not a whole zip")
    with pytest.raises(ConfigError, match="torn.pt is not a loadable rsl-rl checkpoint"):
        play(compose("play", [f"run={run.run_dir}", f"checkpoint={tmp_path / 'torn.pt'}"]))
    with pytest.raises(ConfigError, match=r"out='.*torn.pt': is an existing file, not a folder"):
        play(compose("play", [f"run={run.run_dir}", f"out={tmp_path / 'torn.pt'}"]))
    monkeypatch.delenv("DISPLAY", raising=False)   # a headless box, also on a host that has a display
    with pytest.raises(ConfigError, match="needs a display"):
        play(compose("play", [f"run={run.run_dir}", "viewer=true", "device=cpu"]), out_dir=tmp_path / "v")
    assert json.loads(json.dumps(run.eval))["from_reset"]


def test_a_run_config_from_before_task_terms_gets_them_from_the_task_yaml():
    from runners.saved_config import TASK_KEYS, with_task_terms

    current = to_dict(compose("run", ["task=cabinet"]))
    old = {**current, "task": {k: v for k, v in current["task"].items() if k not in TASK_KEYS}}
    assert with_task_terms(old)["task"] == current["task"]
    assert with_task_terms(current) is current


def test_a_reward_saved_before_the_pi_h_command_and_the_amp_algorithm_reads_as_today():
    from runners.saved_config import OLD_STYLE_TERM, OLD_TRACKING_TERM, with_current_reward

    ours = to_dict(compose("run", ["reward=ours", "reward.commands.pi_h.artifact=/p.mcap"]))
    old = {k: v for k, v in ours["reward"].items() if k != "commands"}
    old["terms"] = {**old["terms"], "track": {"func": OLD_TRACKING_TERM, "weight": 50.0, "params": {
        "artifact": "/p.mcap", "norm": "l2sq", "scale": 2.0, "dtype": "auto"}}}   # weight x scale = 100
    assert with_current_reward({**ours, "reward": old})["reward"] == ours["reward"]
    amp = to_dict(compose("run", ["reward=amp"]))
    cfg = amp["reward"]["algorithm"]["amp_cfg"]
    old = {**{k: v for k, v in amp["reward"].items() if k != "observations"}, "algorithm": {"class_name": "runners.amp:AMPPPO"},
           "terms": {"amp": {"func": OLD_STYLE_TERM, "weight": 1.0, "params": {**cfg, "window": 4}}, **amp["reward"]["terms"]}}
    assert with_current_reward({**amp, "reward": old})["reward"] == amp["reward"]
    assert with_current_reward(ours) is ours


def test_a_robot_saved_without_its_module_and_a_moved_cabinet_term_read_as_today():
    from runners.saved_config import current

    now = to_dict(compose("run", ["task=cabinet", "reward=dense", "robot=svh"]))
    old = {**now, "robot": {k: v for k, v in now["robot"].items() if k != "module"},
           "task": {**now["task"], "dense_terms": {name: {**t, "func": t["func"].replace("envs.tasks.cabinet:", "envs.rewards:")}
                                                   for name, t in now["task"]["dense_terms"].items()}}}
    assert old["task"] != now["task"]   # the cabinet's dense terms did name envs.rewards before
    assert current(old)["robot"] == now["robot"] and current(old)["task"] == now["task"]


def test_resume_auto_continues_a_checkpoint_written_with_the_old_reward_keys(tmp_path):
    import torch

    from runners import resume
    from runners.saved_config import OLD_TRACKING_TERM

    ours = to_dict(compose("run", ["reward=ours"]))
    old = {**ours, "reward": {k: v for k, v in ours["reward"].items() if k != "commands"}}
    old["reward"]["terms"] = {**old["reward"]["terms"], "track": {"func": OLD_TRACKING_TERM, "weight": 100.0, "params": {
        "artifact": None, "norm": "l2sq", "scale": 1.0, "dtype": "auto"}}}
    torch.save({"iter": 3, "infos": {"config": old}}, tmp_path / "model_3.pt")
    assert resume.plan("auto", tmp_path, ours).checkpoint
    old["reward"]["terms"]["track"]["params"]["norm"] = "l1mean"     # another run: refused, naming the key
    torch.save({"iter": 4, "infos": {"config": old}}, tmp_path / "model_4.pt")
    with pytest.raises(ConfigError, match="reward.terms.track.params.norm"):
        resume.plan("auto", tmp_path, ours)


def test_the_kept_model_saved_with_the_old_reward_keys_still_plays(tmp_path):
    # the reward=ours model kept on 2026-12-18 (tests/data/): its .hydra/config.yaml names the
    # tracking term of before the Π_h command
    from runners.saved_config import OLD_TRACKING_TERM

    folder = Path(__file__).resolve().parent / "data" / "kept_ours_2026-12-18"
    assert OLD_TRACKING_TERM in (folder / ".hydra" / "config.yaml").read_text()
    result = play(compose("play", [f"run={folder}", "steps=5", "video=false", "device=cpu"]), out_dir=tmp_path)
    s = result.summary
    assert s["steps"] == 5 and s["iteration"] == 69 and 0 < s["pred_err_mm"] < 100 and s["mean_reward"] < 0
