"""The ``predictor`` artifact (stage 2 output), schema version 1: its key, writer and readers
(:mod:`predictor.build` trains and caches it).

SCHEMA. File ``<artifacts_dir>/predictor/<key>/predictor.mcap`` with key =
``cache_key(predictor config group, human_motion digest, SCHEMA_VERSION, MODEL_REVISION)``:

* metadata ``trackrl``: stage="predictor", config = the resolved ``predictor`` group (+ ``fps``),
  upstream = {"human_motion": sha256 of human_motion.mcap}.
* attachment ``model.pt`` (torch): ``{"model_config": ModelConfig dict, "state_dict": ...}``; the
  state dict holds the normalisation buffers (pos_mean, pos_std, out_std; table frame, metres).
* attachment ``normalization.npz``: the same three arrays, for readers without torch.
* JSON ``/predictor/model_config``: one message, the ModelConfig (context, max_objects, ...).
* JSON ``/predictor/metrics``: one message: ``eval`` (see :mod:`predictor.evaluate`:
  one_step_mm and drift_mm per method and fingertip), ``timing``, ``table`` (printed text).
* JSON ``/predictor/train_log``: one message per epoch {epoch, step, train_loss, val_loss}.
  (Log times are wall-clock, at writing; the rollouts follow at the data's frame rate.)
* protobuf ``/predictor/rollouts`` (foxglove.SceneUpdate, frame "table"): validation sequences,
  true fingertips (green), one-step predictions (red) and object clouds.
Next to the file: ``predictor_eval.png`` (error bars and drift curves) and ``checkpoint.pt``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from trackrl_core.artifacts import Artifact, ArtifactWriter
from trackrl_core.cache import cache_key
from trackrl_core.errors import ArtifactError
from predictor.model import ModelConfig, Predictor
from trackrl_core.schemas import ANY_MAP, INT, INT_LIST, NUM, STR, obj

STAGE = "predictor"
SCHEMA_VERSION = 1
# bumped whenever the network computes a different function for the same config: part of the key,
# so artifacts trained by older code are not mistaken for current ones
MODEL_REVISION = 2
MODEL_CONFIG_SCHEMA = obj({"context": INT, "layers": INT, "heads": INT, "hidden": INT, "mlp_ratio": INT,
                           "pointnet": INT_LIST, "max_objects": INT, "num_points": INT, "vocab": INT,
                           "position": STR, "max_timestep": INT, "output": STR, "fps": NUM},
                          title="Π_h's ModelConfig")
METRICS_SCHEMA = obj({"eval": {**ANY_MAP, "properties": {"split": STR, "sequences": INT}},
                      "timing": {**ANY_MAP, "additionalProperties": True}, "table": STR},
                     title="validation errors (predictor.evaluate), timings, printed table")
TRAIN_LOG_SCHEMA = obj({"epoch": INT, "step": INT, "train_loss": NUM, "val_loss": NUM},
                       required=["epoch", "step", "train_loss"], title="one training epoch")


def stage_key(predictor_cfg: dict, motion_digest: str) -> str:
    return cache_key(predictor_cfg, motion_digest, SCHEMA_VERSION, MODEL_REVISION)


def write_predictor(path: Path, pcfg: dict, model: Predictor, *, fps: float, key: str, motion_digest: str,
                    metrics: dict, timing: dict, table: str, history: list[dict], viz) -> None:
    """Write ``predictor.mcap`` (the SCHEMA above) for a trained ``model`` (moved to the CPU)."""
    cpu = model.to("cpu")
    with ArtifactWriter(path, stage=STAGE, schema_version=SCHEMA_VERSION,
                        config={**pcfg, "fps": fps}, upstream={"human_motion": motion_digest},
                        key=key) as w:
        w.attach_torch("model.pt", {"model_config": cpu.cfg.to_dict(), "state_dict": cpu.state_dict()})
        w.attach_arrays("normalization.npz", cpu.normalization())
        w.write("/predictor/model_config", cpu.cfg.to_dict(), schema=MODEL_CONFIG_SCHEMA)
        w.write("/predictor/metrics", {"eval": metrics, "timing": timing, "table": table}, schema=METRICS_SCHEMA,
                volatile=True)   # its timing (seconds, steps/s) differs between identical trainings
        for h in history:
            w.write("/predictor/train_log", h, schema=TRAIN_LOG_SCHEMA)
        _write_rollouts(w, viz, fps)


def _write_rollouts(w: ArtifactWriter, viz, fps: float) -> None:
    from trackrl_core import foxglove

    frame, start = 0, w.timeline()
    for true, pred, clouds, mask in viz:
        for t in range(true.shape[0]):
            t_ns = start + int(round(frame / fps * 1e9))
            ents = {"true_fingertips": (true[t], (0.1, 0.8, 0.2, 1.0)),
                    "predicted_fingertips": (pred[t], (0.9, 0.1, 0.1, 1.0))}
            for k in np.nonzero(mask)[0]:
                ents[f"object_{k}"] = (clouds[t, k], foxglove.PALETTE[k % len(foxglove.PALETTE)])
            w.write_proto("/predictor/rollouts",
                          foxglove.scene_update(t_ns, ents, sphere_size=0.006, frame_id="table",
                                                sizes={"true_fingertips": 0.015,
                                                       "predicted_fingertips": 0.012},
                                                delete_all=(t == 0)), log_time_ns=t_ns, volatile=True)
            frame += 1
        frame += int(fps)


def load_predictor(artifact_or_path, device: str | torch.device = "cpu") -> Predictor:
    """Π_h from a predictor artifact (or its path): eval-mode module on ``device`` with ``.meta``."""
    art = artifact_or_path if isinstance(artifact_or_path, Artifact) else \
        Artifact(Path(artifact_or_path), stage=STAGE, schema_version=SCHEMA_VERSION)
    if art.meta.stage != STAGE or art.meta.schema_version != SCHEMA_VERSION:
        raise ArtifactError(f"{art.path}: is a '{art.meta.stage}' v{art.meta.schema_version} artifact, "
                            f"expected '{STAGE}' v{SCHEMA_VERSION}")
    blob = art.torch("model.pt")
    try:
        model = Predictor(ModelConfig.from_dict(blob["model_config"]))
        model.load_state_dict(blob["state_dict"])
    except (KeyError, RuntimeError) as e:
        raise ArtifactError(f"{art.path}: model.pt does not match this trackrl's predictor ({e})") from e
    return model.to(device).eval()


def metrics(artifact: Artifact) -> dict:
    msgs = list(artifact.messages("/predictor/metrics"))
    if not msgs:
        raise ArtifactError(f"{artifact.path}: no /predictor/metrics message")
    return json.loads(json.dumps(msgs[0]))
