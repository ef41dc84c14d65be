"""The ``speed`` group's PPO-update options as the agent config rsl-rl builds from.

``conf/speed/default.yaml`` says what each does; :class:`runners.ppo.CappedLrPPO` and
:class:`runners.models.PointNetMLPModel` implement them. An option that is off adds nothing to the
agent config, so the runner dict (and a checkpoint's recorded config) of a run without speed options
is what it was before they existed.
"""

from __future__ import annotations

import copy

COMPILE_MODES = ("default", "max-autotune-no-cudagraphs")   # rsl-rl refuses its CUDA-graph modes


def apply_speed(agent: dict, speed: dict) -> dict:
    """``agent`` (not mutated) with the update's speed options of ``speed`` merged in."""
    out = copy.deepcopy(agent)
    alg = out["algorithm"]
    if speed.get("fused_adam"):
        alg["fused_optimizer"] = True
    if speed.get("share_pointnet"):
        alg["share_pointnet"] = True
    if speed.get("pool_first"):
        for m in ("actor", "critic"):
            out[m]["pool_first"] = True
    if speed.get("compile") is not None:
        out["torch_compile_mode"] = str(speed["compile"])
    return out
