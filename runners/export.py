"""The trained actor as ONNX (deterministic: the Gaussian's mean).

Inputs: ``obs`` [B, Dp] = the actor's 1-D observation groups concatenated in ``obs_groups.actor``
order (normalised inside the graph with the saved empirical normaliser) and one input per cloud group
(``cloud`` [B, O*P*3]); output ``actions`` [B, num_actions]. The batch axis is dynamic.
"""

from __future__ import annotations


import os
import warnings
from pathlib import Path

import numpy as np
import torch


def export_actor_onnx(actor: torch.nn.Module, path: str | os.PathLike) -> Path:
    """Write ``actor.as_onnx()`` to ``path`` (parent folders created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = actor.as_onnx(verbose=False)
    model = model.to("cpu").eval()
    dummy = model.get_dummy_inputs()
    dynamic = {name: {0: "batch"} for name in [*model.input_names, *model.output_names]}
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        torch.onnx.export(model, dummy, str(path), export_params=True, opset_version=18,
                          input_names=model.input_names, output_names=model.output_names,
                          dynamic_axes=dynamic, dynamo=False)
    import onnx

    onnx.checker.check_model(onnx.load(str(path)))
    return path


def run_onnx(path: str | os.PathLike, inputs: dict[str, np.ndarray]) -> np.ndarray:
    """Evaluate an exported actor with onnx's reference evaluator (no onnxruntime needed)."""
    from onnx.reference import ReferenceEvaluator

    return ReferenceEvaluator(str(path)).run(None, {k: v.astype(np.float32) for k, v in inputs.items()})[0]


def onnx_bytes(path: str | os.PathLike) -> bytes:
    with open(path, "rb") as f:
        return f.read()



