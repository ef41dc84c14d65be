"""``run.mcap``: the stage-3 artifact of one training run (stage ``run``, schema version 1).

SCHEMA (version 1), on top of the common layout of :mod:`trackrl_core.artifacts`:

metadata ``trackrl``
    ``config``    the run's resolved Hydra config
    ``upstream``  ``{"predictor": <sha256 of the stage-2 predictor.mcap>}`` (empty for reward=task/dense)
Log times are wall-clock ns (:mod:`trackrl_core.artifacts`): each iteration when it was logged, the eval
rollout after the last one at its control rate, the summaries after that.

JSON channels (schemas: ``ITERATION_SCHEMA``, ``EVAL_SUMMARY_SCHEMA``, ``RUN_SUMMARY_SCHEMA``)
    ``/train/iteration``  one message per learning iteration (``wall_time``: Unix seconds):
        ``iteration``, ``agent_steps`` (env transitions so far, all worlds), ``steps_per_s``
        (rsl-rl's collection+learning throughput, all torchrun ranks), ``env_steps_per_s``
        (world-steps/s of rank 0's env.step alone, end to end incl. Π_h), ``pi_h_share`` / ``pi_h_ms_per_step`` (only with
        ``profile=true``), ``learning_rate``, ``action_std``, ``loss`` {value, surrogate, entropy},
        ``success_rate`` (first ``extras["log"]`` key containing "success", or null),
        ``mean_return``, ``mean_episode_length`` (rsl-rl's 100-episode buffers, when episodes ended),
        ``log`` {every extras["log"] key: mean over the iteration} — the per-term returns
        (``Episode_Reward/<term>`` or whatever the env's reward manager logs) and the env's commands'
        metrics (``/track/pred_err_mm``: Π_h's prediction error, mm; runs before the Π_h command also
        logged ``/track/r_track``, the per-step mean of r_track).
    ``/eval/summary``     one message: ``steps``, ``worlds``, ``from_reset``, ``mean_reward``,
        ``success_rate``, ``pred_err_mm`` (mean Π_h error over the rollout, null without the Π_h command).
    ``/run/summary``      one message: ``iterations``, ``learning_rate``, ``agent_steps``,
        ``wall_s``, ``run_dir``, ``onnx`` (file name), ``resumed_from`` (iteration or null),
        ``device``, ``predictor_artifact`` (path of the predictor.mcap the Π_h command used, or null),
        ``world_size`` (torchrun processes, 1 GPU each; ``agent_steps`` counts all of them).
Foxglove channels of the evaluation rollout (:mod:`runners.rollout`: deterministic, from a reset;
one message per step, the shown worlds side by side ``world_spacing`` m apart along y; frames of
:mod:`trackrl_core.foxglove_scene`; the layout ``docs/foxglove_layout.json`` shows them)
    ``/eval/model``       ``foxglove.SceneUpdate``: the scene's bodies (robot, table, objects as
        meshes, drawer, bin) as frame-locked entities, at the first step and again for an object
        slot whose mesh changed (a world reset mid-rollout).
    ``/eval/tf``          ``foxglove.FrameTransforms``: table -> world<w> -> world<w>/<body>.
    ``/eval/scene``       ``foxglove.SceneUpdate``: per world ``w`` entities ``world<w>/fingertips``
        (robot's mapped fingertips kʳ, blue spheres, 1.5 cm) and ``world<w>/prediction`` (Π_h's k̂ʰ
        for the same step, orange spheres), frame ``table``.
    ``/eval/objects``     ``foxglove.PointCloud``: the present objects' clouds of the shown worlds.
Attachments
    ``actor.pt``     ``{"state_dict", "obs_groups", "num_actions", "class_name", "config"}``
                     (the final actor, incl. its observation normaliser)
    ``policy.onnx``  the same actor exported by :mod:`runners.export`
    ``eval.npz``     the rollout's arrays (:mod:`runners.rollout`): ``fingertips``, ``prediction``,
                     ``clouds``, ``object_mask``, ``reward``, ``done``, ``qpos``, ``mocap_pos/quat``,
                     ``object_pos/quat``, the object slots' ``geom_*``, ``rewarded``, ``dt``
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from trackrl_core.artifacts import ArtifactWriter
from trackrl_core.foxglove import FINGERTIPS_RGBA, PREDICTION_RGBA
from trackrl_core.schemas import ANY_MAP, BOOL, INT, INT_OR_NULL, NUM, NUM_MAP, NUM_OR_NULL, STR, STR_OR_NULL, obj

STAGE = "run"
SCHEMA_VERSION = 1
ITERATION_TOPIC = "/train/iteration"
ROLLOUT_TOPICS = ("/eval/model", "/eval/tf", "/eval/scene", "/eval/objects")

ITERATION_SCHEMA = obj({
    "iteration": INT, "agent_steps": INT, "wall_time": NUM, "collect_s": NUM, "learn_s": NUM,
    "steps_per_s": NUM, "env_steps_per_s": NUM_OR_NULL, "pi_h_share": NUM, "pi_h_ms_per_step": NUM,
    "learning_rate": NUM, "action_std": NUM, "loss": NUM_MAP, "success_rate": NUM_OR_NULL,
    "mean_return": NUM, "mean_episode_length": NUM, "log": NUM_MAP,
}, required=["iteration", "agent_steps", "wall_time", "learning_rate", "action_std", "loss", "log"],
    title="one PPO learning iteration")
EVAL_SUMMARY_SCHEMA = obj({"steps": INT, "worlds": INT, "from_reset": BOOL, "mean_reward": NUM_OR_NULL,
                           "success_rate": NUM_OR_NULL, "pred_err_mm": NUM_OR_NULL},
                          title="the deterministic evaluation rollout")
RUN_SUMMARY_SCHEMA = obj({
    "iterations": INT, "learning_rate": NUM, "agent_steps": INT, "world_size": INT, "wall_s": NUM,
    "run_dir": STR, "onnx": STR, "resumed_from": INT_OR_NULL, "stopped_early": STR_OR_NULL,
    "device": STR, "predictor_artifact": STR_OR_NULL, "videos": {"type": "array", "items": STR},
    "policy": ANY_MAP,
}, required=["iterations", "learning_rate", "agent_steps", "world_size", "wall_s", "run_dir", "onnx",
             "resumed_from", "stopped_early", "device", "predictor_artifact"], title="the run")


def _markers(arrays: dict, t: int, spacing: float, timestamp_ns: int):
    from trackrl_core.foxglove import scene_update

    entities = {}
    for w in range(arrays["fingertips"].shape[1]):
        offset = np.array([0.0, w * spacing, 0.0])
        entities[f"world{w}/fingertips"] = (arrays["fingertips"][t, w] + offset, FINGERTIPS_RGBA)
        entities[f"world{w}/prediction"] = (arrays["prediction"][t, w] + offset, PREDICTION_RGBA)
    return scene_update(timestamp_ns, entities, sphere_size=0.015)


def _cloud(arrays: dict, t: int, spacing: float, timestamp_ns: int):
    from trackrl_core.foxglove import point_cloud

    pts = []
    for w in range(arrays["clouds"].shape[1]):
        present = arrays["object_mask"][t, w].astype(bool)
        pts.append(arrays["clouds"][t, w][present].reshape(-1, 3) + np.array([0.0, w * spacing, 0.0]))
    return point_cloud(timestamp_ns, np.concatenate(pts).astype(np.float32) if pts else np.zeros((0, 3), np.float32))


def write_rollout(w: ArtifactWriter, arrays: dict, model, spacing: float) -> None:
    """The rollout's Foxglove channels (``ROLLOUT_TOPICS``) from the recorded arrays; ``model``: the
    env's ``mj_model`` (None: markers and clouds only)."""
    from envs.replay import VARIANT_FIELDS, HostReplay
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from trackrl_core.foxglove_scene import body_entities, drawn_bodies, frame_transforms

    start, dt_ns = w.timeline(), int(round(float(arrays["dt"]) * 1e9))
    replay = HostReplay(model, arrays["variant_geoms"]) if model is not None else None
    bodies = drawn_bodies(replay.model) if replay else []
    slot_bodies = sorted({int(replay.model.geom_bodyid[g]) for g in arrays["variant_geoms"]} & set(bodies)) if replay else []
    shown = {}
    for t in range(arrays["fingertips"].shape[0]):
        t_ns = start + t * dt_ns
        if replay is not None:
            xpos, xquat, update = {}, {}, SceneUpdate()
            for wi in range(arrays["qpos"].shape[1]):
                replay.pose(arrays, t, wi)
                xpos[wi], xquat[wi] = replay.frames()
                key = b"".join(arrays[f][t, wi].tobytes() for f in VARIANT_FIELDS)
                if wi not in shown or shown[wi] != key:   # the scene once, then slots whose mesh changed
                    update.entities.extend(body_entities(replay.model, wi, bodies if wi not in shown else slot_bodies,
                                                         t_ns).entities)
                    shown[wi] = key
            if len(update.entities):
                w.write_proto("/eval/model", update, log_time_ns=t_ns)
            w.write_proto("/eval/tf", frame_transforms(replay.model, xpos, xquat, spacing, bodies, t_ns), log_time_ns=t_ns)
        w.write_proto("/eval/scene", _markers(arrays, t, spacing, t_ns), log_time_ns=t_ns)
        w.write_proto("/eval/objects", _cloud(arrays, t, spacing, t_ns), log_time_ns=t_ns)


def write_run_artifact(path: str | os.PathLike, *, config: dict, upstream: dict, curves: list[dict],
                       summary: dict, eval_arrays: dict | None, eval_summary: dict | None,
                       actor_blob: dict, onnx_path: str | os.PathLike | None, scene_model=None,
                       world_spacing: float = 1.2) -> Path:
    """Write the run artifact atomically (see SCHEMA). ``scene_model``: the env's ``mj_model`` for
    the Foxglove scene of the eval rollout."""
    with ArtifactWriter(path, stage=STAGE, schema_version=SCHEMA_VERSION, config=config,
                        upstream=upstream) as w:
        timed = all("wall_time" in row for row in curves)   # rows of older checkpoints: all at writing
        for row in curves:
            w.write(ITERATION_TOPIC, row, log_time_ns=int(row["wall_time"] * 1e9) if timed else None,
                    schema=ITERATION_SCHEMA)
        if eval_arrays is not None:
            write_rollout(w, eval_arrays, scene_model, world_spacing)
            w.attach_arrays("eval.npz", eval_arrays)
        if eval_summary is not None:
            w.write("/eval/summary", eval_summary, schema=EVAL_SUMMARY_SCHEMA)
        w.write("/run/summary", summary, schema=RUN_SUMMARY_SCHEMA)
        w.attach_torch("actor.pt", actor_blob)
        if onnx_path is not None:
            with open(onnx_path, "rb") as f:
                w.attach("policy.onnx", f.read(), "application/onnx")
    return Path(path)
