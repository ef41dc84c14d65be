"""The trained actor as ONNX (deterministic: the Gaussian's mean).

Inputs: ``obs`` [B, Dp] = the actor's 1-D observation groups concatenated in ``obs_groups.actor``
order (normalised inside the graph with the saved empirical normaliser) and one input per cloud group
(``cloud`` [B, O*P*3]); output ``actions`` [B, num_actions]. The batch axis is dynamic.

Metadata (``metadata_props``, each value JSON; :func:`policy_metadata`, as mjlab attaches to its
exported policies): ``observation_layout`` (per actor group its slices: name, start, size, unit),
``joint_names`` / ``actuator_names`` (action order), ``default_joint_pos``, ``action_scaling`` (how an
action in [-1, 1] becomes servo targets: arm ``delta`` = arm_speed x control_dt x a rad per step
from the previous target, hand ``absolute`` = low + (a + 1) / 2 x (high - low)), ``control_dt``,
``robot``, ``task``, ``obs_groups``.
"""

from __future__ import annotations

import io
import json
import os
import warnings
from pathlib import Path

import numpy as np
import torch

from trackrl_core import atomic


def policy_metadata(env, obs_groups: list[str]) -> dict:
    """What a deployment needs to feed and read the exported actor (see module docstring)."""
    from envs.observations import policy_layout

    r = env.robot
    layout, start = {"policy": []}, 0
    for name, size, unit in policy_layout(env):
        layout["policy"].append({"name": name, "start": start, "size": size, "unit": unit})
        start += size
    o, p = (int(v) for v in env.object_clouds.shape[1:3])
    layout["cloud"] = [{"name": "object_clouds", "start": 0, "size": o * p * 3, "shape": [o, p, 3],
                        "unit": "m, table frame, object-major"}]
    rng = r.ctrl_range
    n_arm = len(r.arm_actuators)
    qadr = env.robot_qadr.cpu().numpy()
    return {
        "obs_groups": list(obs_groups), "observation_layout": {g: layout[g] for g in obs_groups if g in layout},
        "joint_names": r.arm_joints + r.hand_joints, "actuator_names": r.actuators,
        "default_joint_pos": [float(v) for v in env.home_qpos.cpu().numpy()[qadr]],
        "action_scaling": {
            "arm": {"mode": "delta", "actuators": r.arm_actuators, "rad_per_step": float(r.arm_speed) * float(env.control_dt),
                    "low": rng[:n_arm, 0].tolist(), "high": rng[:n_arm, 1].tolist()},
            "hand": {"mode": "absolute", "actuators": r.hand_actuators,
                     "low": rng[n_arm:, 0].tolist(), "high": rng[n_arm:, 1].tolist()}},
        "control_dt": float(env.control_dt), "robot": r.name, "task": env.task.name,
    }


def export_actor_onnx(actor: torch.nn.Module, path: str | os.PathLike, metadata: dict | None = None) -> Path:
    """Write ``actor.as_onnx()`` to ``path`` (parent folders created), with ``metadata`` (values
    JSON-encoded) in the model's ``metadata_props``; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = actor.as_onnx(verbose=False)
    model = model.to("cpu").eval()
    dummy = model.get_dummy_inputs()
    dynamic = {name: {0: "batch"} for name in [*model.input_names, *model.output_names]}
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        buf = io.BytesIO()   # in memory: the file appears only once, complete (trackrl_core.atomic)
        torch.onnx.export(model, dummy, buf, export_params=True, opset_version=18,
                          input_names=model.input_names, output_names=model.output_names,
                          dynamic_axes=dynamic, dynamo=False)
    import onnx

    model_proto = onnx.load_model_from_string(buf.getvalue())
    for key, value in (metadata or {}).items():
        model_proto.metadata_props.add(key=key, value=json.dumps(value))
    onnx.checker.check_model(model_proto)
    atomic.write_bytes(path, model_proto.SerializeToString())
    return path


def onnx_metadata(path: str | os.PathLike) -> dict:
    """The exported actor's metadata (JSON-decoded)."""
    import onnx

    return {p.key: json.loads(p.value) for p in onnx.load(str(path)).metadata_props}


def run_onnx(path: str | os.PathLike, inputs: dict[str, np.ndarray]) -> np.ndarray:
    """Evaluate an exported actor with onnx's reference evaluator (no onnxruntime needed)."""
    from onnx.reference import ReferenceEvaluator

    return ReferenceEvaluator(str(path)).run(None, {k: v.astype(np.float32) for k, v in inputs.items()})[0]
