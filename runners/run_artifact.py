"""``run.mcap``: the stage-3 artifact of one training run (stage ``run``, schema version 1).

SCHEMA (version 1), on top of the common layout of :mod:`trackrl.artifacts`:

metadata ``trackrl``
    ``config``    the run's resolved Hydra config
    ``upstream``  ``{"predictor": <sha256 of the stage-2 predictor.mcap>}`` (empty for reward=task/dense)
JSON channels
    ``/train/iteration``  one message per learning iteration, log time = iteration index:
        ``iteration``, ``agent_steps`` (env transitions so far, all worlds), ``steps_per_s``
        (rsl-rl's collection+learning throughput, all torchrun ranks), ``env_steps_per_s``
        (world-steps/s of rank 0's env.step alone, end to end incl. Π_h), ``pi_h_share`` / ``pi_h_ms_per_step`` (only with
        ``profile=true``), ``learning_rate``, ``action_std``, ``loss`` {value, surrogate, entropy},
        ``success_rate`` (first ``extras["log"]`` key containing "success", or null),
        ``mean_return``, ``mean_episode_length`` (rsl-rl's 100-episode buffers, when episodes ended),
        ``log`` {every extras["log"] key: mean over the iteration} — the per-term returns
        (``Episode_Reward/<term>`` or whatever the env's reward manager logs), ``/track/r_track``,
        ``/track/pred_err_mm``.
    ``/eval/summary``     one message: ``steps``, ``worlds``, ``mean_reward``, ``success_rate``,
        ``pred_err_mm`` (mean Π_h error over the rollout, null without a tracking term).
    ``/run/summary``      one message: ``iterations``, ``learning_rate``, ``agent_steps``,
        ``wall_s``, ``run_dir``, ``onnx`` (file name), ``resumed_from`` (iteration or null),
        ``device``, ``predictor_artifact`` (path of the predictor.mcap the tracking term used, or null),
        ``world_size`` (torchrun processes, 1 GPU each; ``agent_steps`` counts all of them).
Foxglove channels (log time = eval step x control dt, in ns; frame ``table``)
    ``/eval/scene``       ``foxglove.SceneUpdate`` per eval step: per world ``w`` an entity
        ``world<w>/fingertips`` (robot's mapped fingertips kʳ, blue spheres, 1.5 cm) and
        ``world<w>/prediction`` (Π_h's k̂ʰ for the same step, orange spheres), worlds side by side
        offset by ``world_spacing`` m along y.
    ``/eval/objects``     ``foxglove.PointCloud`` per eval step: the present objects' clouds of the
        shown worlds (float32 x, y, z), same offsets.
Attachments
    ``actor.pt``     ``{"state_dict", "obs_groups", "num_actions", "class_name", "config"}``
                     (the final actor, incl. its observation normaliser)
    ``policy.onnx``  the same actor exported by :mod:`runners.export`
    ``eval.npz``     ``fingertips`` [T, W, 5, 3], ``prediction`` [T, W, 5, 3], ``clouds``
                     [T, W, O, P, 3], ``object_mask`` [T, W, O], ``reward`` [T, W],
                     ``rewarded`` [5], ``dt`` []
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from trackrl.artifacts import ArtifactWriter

STAGE = "run"
SCHEMA_VERSION = 1
ITERATION_TOPIC = "/train/iteration"


FINGERTIPS_RGBA = (0.2, 0.45, 1.0, 1.0)
PREDICTION_RGBA = (1.0, 0.55, 0.1, 0.9)


def _scene(arrays: dict, t: int, spacing: float, timestamp_ns: int):
    from trackrl.foxglove import scene_update

    entities = {}
    for w in range(arrays["fingertips"].shape[1]):
        offset = np.array([0.0, w * spacing, 0.0])
        entities[f"world{w}/fingertips"] = (arrays["fingertips"][t, w] + offset, FINGERTIPS_RGBA)
        entities[f"world{w}/prediction"] = (arrays["prediction"][t, w] + offset, PREDICTION_RGBA)
    return scene_update(timestamp_ns, entities, sphere_size=0.015)


def _cloud(arrays: dict, t: int, spacing: float, timestamp_ns: int):
    from trackrl.foxglove import point_cloud

    pts = []
    for w in range(arrays["clouds"].shape[1]):
        present = arrays["object_mask"][t, w].astype(bool)
        pts.append(arrays["clouds"][t, w][present].reshape(-1, 3) + np.array([0.0, w * spacing, 0.0]))
    return point_cloud(timestamp_ns, np.concatenate(pts).astype(np.float32) if pts else np.zeros((0, 3), np.float32))


def write_run_artifact(path: str | os.PathLike, *, config: dict, upstream: dict, curves: list[dict],
                       summary: dict, eval_arrays: dict | None, eval_summary: dict | None,
                       actor_blob: dict, onnx_path: str | os.PathLike | None,
                       world_spacing: float = 1.2) -> Path:
    """Write the run artifact atomically (see SCHEMA)."""
    with ArtifactWriter(path, stage=STAGE, schema_version=SCHEMA_VERSION, config=config,
                        upstream=upstream) as w:
        for row in curves:
            w.write(ITERATION_TOPIC, row, log_time_ns=int(row["iteration"]))
        if eval_arrays is not None:
            dt_ns = int(round(float(eval_arrays["dt"]) * 1e9))
            for t in range(eval_arrays["fingertips"].shape[0]):
                w.write_proto("/eval/scene", _scene(eval_arrays, t, world_spacing, t * dt_ns), log_time_ns=t * dt_ns)
                w.write_proto("/eval/objects", _cloud(eval_arrays, t, world_spacing, t * dt_ns), log_time_ns=t * dt_ns)
            w.attach_arrays("eval.npz", eval_arrays)
        if eval_summary is not None:
            w.write("/eval/summary", eval_summary)
        w.write("/run/summary", summary)
        w.attach_torch("actor.pt", actor_blob)
        if onnx_path is not None:
            with open(onnx_path, "rb") as f:
                w.attach("policy.onnx", f.read(), "application/onnx")
    return Path(path)



