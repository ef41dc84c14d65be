"""Stage 2 as a cached job: ``predictor_artifact(cfg)`` finds ``predictor.mcap`` in the cache or
trains Π_h on the stage-1 artifact (taken from its cache or built first) and writes it.

The artifact's contents are :mod:`predictor.artifact`; the training loop is
:mod:`predictor.fit`, the validation metrics :mod:`predictor.evaluate`. Next to the
file: ``predictor_eval.png`` (error bars and drift curves) and ``checkpoint.pt`` (the loop's resumable
checkpoint).
"""

from __future__ import annotations

from pathlib import Path

import torch

from data_pipeline import human_motion_artifact
from trackrl_core.artifacts import Artifact
from trackrl_core.cache import artifacts_dir, cached
from trackrl_core.devices import resolve_device
from predictor.artifact import SCHEMA_VERSION, STAGE, stage_key, write_predictor
from predictor.data import load_motion, open_motion
from trackrl_core.config_schema import STAGE2
from trackrl_core.stage import setup_torch, to_dict
from trackrl_core.validation import validate

PLOT_NAME = "predictor_eval.png"
CHECKPOINT_NAME = "checkpoint.pt"


def predictor_artifact(cfg, *, motion: Artifact | str | Path | None = None, tb_dir: Path | None = None,
                       log=print) -> Artifact:
    """The stage-2 artifact for ``cfg`` (a ``predictor_train`` config): stage 1 is taken from its
    cache or built (``data_pipeline.human_motion_artifact``) unless ``motion`` is given, then
    stage 2 from its cache or trained now (``cfg.force`` retrains; ``cfg.resume`` continues from
    the key's checkpoint)."""
    validate(cfg, STAGE2)   # every bad value refused before stage 1 or 2 does any work
    if motion is None:
        motion = human_motion_artifact(cfg)
    motion = open_motion(motion)
    pcfg = to_dict(cfg["predictor"])
    key = stage_key(pcfg, motion.digest)
    device = torch.device(resolve_device(cfg["device"]))
    setup_torch(str(device))
    force = bool(cfg["force"])

    def make(path: Path) -> None:
        data = load_motion(motion)
        warn_cost(pcfg, data, device, log)
        # force retrains from scratch; otherwise an interrupted run's checkpoint is continued
        train_and_write(pcfg, data, path, key=key, motion_digest=motion.digest, device=device,
                        resume=bool(cfg["resume"]) and not force, tb_dir=tb_dir,
                        progress=bool(cfg["progress"]), log=log)

    return cached(STAGE, key, artifacts_dir(cfg), make, schema_version=SCHEMA_VERSION, force=force, log=log)


CPU_FLOPS = 1e10       # a CPU core's training throughput, roughly (what the cost estimate assumes)
WARN_SECONDS = 600     # a stage-2 job estimated longer than this on a CPU is announced before it starts


def training_cost(pcfg: dict, data) -> tuple[float, float]:
    """(parameters, training FLOPs) of ``pcfg`` on ``data``: 6 x parameters per scored position, and an
    epoch scores every training position once, each inside a window that also runs its history."""
    from predictor.model import ModelConfig, build_model

    with torch.device("meta"):   # the parameter count without allocating them
        model = build_model(ModelConfig.from_dict({**pcfg["model"], "fps": data.fps}))
    params = float(sum(p.numel() for p in model.parameters()))
    frames = float(data.lengths[data.sequences(0)].sum())
    window, r = int(pcfg["train"]["window"]), model.cfg.receptive_field
    per_position = window / max(1, window - r + 1)
    return params, 6.0 * params * frames * per_position * int(pcfg["train"]["epochs"])


def warn_cost(pcfg: dict, data, device: torch.device, log=print) -> None:
    """Before a long stage 2 on the CPU (the paper-size Π_h: hours), say so and how to get the fast path."""
    if device.type != "cpu":
        return
    params, flops = training_cost(pcfg, data)
    hours = flops / CPU_FLOPS / 3600
    if hours * 3600 < WARN_SECONDS:
        return
    log(f"[predictor] warning: training Π_h ({params / 1e6:.1f} M parameters, {pcfg['train']['epochs']} epochs) "
        f"on the CPU: up to about {hours:.1f} h here (it is a GPU job). For the fast path stop now (Ctrl-C: a "
        f"checkpoint within a step) and use predictor=tiny (python -m predictor.train) or scale=demo "
        f"(python -m trackrl.run), or device=cuda on a GPU machine")


def train_and_write(pcfg: dict, data, path: Path, *, key: str, motion_digest: str,
                    device: torch.device, resume: bool, tb_dir: Path | None, progress: bool, log=print):
    from predictor.evaluate import evaluate, format_table, plot, viz_sequences
    from predictor.fit import train_predictor

    path = Path(path)
    model, history, timing = train_predictor(pcfg, data, path.parent / CHECKPOINT_NAME, device=device,
                                             resume=resume, tb_dir=tb_dir, progress=progress, log=log)
    data_dev = data.to(device)
    metrics = evaluate(model, data_dev, pcfg["eval"], timing["window"])
    table = format_table(metrics)
    log(table)
    viz = viz_sequences(model, data_dev, int(pcfg["eval"]["viz_sequences"]))
    write_predictor(path, pcfg, model, fps=data.fps, key=key, motion_digest=motion_digest, metrics=metrics,
                    timing=timing, table=table, history=history, viz=viz)
    plot(metrics, path.parent / PLOT_NAME, title=f"Π_h ({pcfg['model']['layers']} layers, "
                                                  f"hidden {pcfg['model']['hidden']})")
    log(f"[predictor] eval plot -> {path.parent / PLOT_NAME}")
