"""The ``speed`` group's PPO-update options as the agent config rsl-rl builds from.

``conf/speed/default.yaml`` says what each does; :class:`runners.ppo.CappedLrPPO` and
:class:`runners.models.PointNetMLPModel` implement them. ``auto`` (the default of ``fused_adam``,
``compile`` and ``pool_first``) is on where the device is CUDA and off on the CPU, where none of them
pays; each keeps the losses (tests/test_update_speed.py). ``pool_first: auto`` stays off for an
activation it would change (not non-decreasing), and ``compile: auto`` for the bf16 update without the
pool first (inductor's NaN gradients, :meth:`runners.ppo.CappedLrPPO.compile`). An option that is off
adds nothing to the agent config, so the runner dict of a run without speed options is what it was
before they existed.
"""

from __future__ import annotations

import copy

from runners.models import MONOTONE_ACTIVATIONS

COMPILE_MODES = ("default", "max-autotune-no-cudagraphs")   # rsl-rl refuses its CUDA-graph modes
AUTO_COMPILE = "default"


def is_cuda(device) -> bool:
    """``device`` (``cuda``, ``cuda:N``, ``cpu``; ``auto`` as conf/run.yaml means it) is a CUDA device."""
    device = str(device)
    if device == "auto":
        import torch

        return torch.cuda.is_available()
    return device.startswith("cuda")


def resolve_speed(speed: dict, agent: dict, device) -> dict:
    """``speed`` with its ``auto`` values decided for ``device`` and ``agent`` (not mutated)."""
    out, cuda = dict(speed), is_cuda(device)
    if out.get("fused_adam") == "auto":
        out["fused_adam"] = cuda
    if out.get("pool_first") == "auto":
        monotone = all(str(agent[m].get("activation", "elu")) in MONOTONE_ACTIVATIONS for m in ("actor", "critic"))
        out["pool_first"] = cuda and monotone
    if out.get("compile") == "auto":
        bf16 = bool(agent["algorithm"].get("use_mixed_precision", False))
        out["compile"] = AUTO_COMPILE if cuda and (out.get("pool_first") is True or not bf16) else None
    return out


def apply_speed(agent: dict, speed: dict, device="cpu") -> dict:
    """``agent`` (not mutated) with the update's speed options of ``speed`` merged in (``auto`` decided
    for ``device``)."""
    out = copy.deepcopy(agent)
    speed = resolve_speed(speed, out, device)
    alg = out["algorithm"]
    if speed.get("fused_adam") is True:
        alg["fused_optimizer"] = True
    if speed.get("share_pointnet"):
        alg["share_pointnet"] = True
    if speed.get("pool_first") is True:
        for m in ("actor", "critic"):
            out[m]["pool_first"] = True
    if speed.get("compile") is not None:
        out["torch_compile_mode"] = str(speed["compile"])
    return out
