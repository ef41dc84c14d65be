"""An up-front memory estimate of the physics for ``num_envs`` worlds, checked before it is allocated.

mujoco-warp allocates every world's state, contacts and constraint rows at once (``put_data``): an
impossible ``num_envs`` would otherwise end in a MemoryError (or a CUDA out-of-memory) deep inside
warp, minutes into a run. Its footprint is linear in the number of worlds, so two tiny allocations
(one and two worlds, a few milliseconds on the device) measure the cost of a world and the fixed part;
:func:`check_physics_memory` refuses a ``num_envs`` whose estimate exceeds the device's free memory,
with the estimate, the free memory and how many worlds would fit.
"""

from __future__ import annotations

import dataclasses

from trackrl_core.atomic import readable_size
from trackrl_core.errors import ConfigError


def _bytes(obj, seen: set[int]) -> int:
    """The bytes of the warp arrays held by ``obj`` (a mujoco-warp Data, its nested structs)."""
    import warp as wp

    if id(obj) in seen:
        return 0
    seen.add(id(obj))
    if isinstance(obj, wp.array):
        return int(obj.capacity or 0)
    if dataclasses.is_dataclass(obj):
        return sum(_bytes(getattr(obj, f.name, None), seen) for f in dataclasses.fields(obj))
    if isinstance(obj, (list, tuple)):
        return sum(_bytes(o, seen) for o in obj)
    return 0


def free_memory(device) -> int | None:
    """Free bytes of a warp device (CUDA: the driver's count; CPU: the host's available memory)."""
    if device.is_cuda:
        import torch

        try:
            return int(torch.cuda.mem_get_info(device.ordinal)[0])
        except Exception:   # no torch CUDA context for it: no estimate, no refusal
            return None
    try:
        with open("/proc/meminfo") as f:
            info = dict(line.split(":", 1) for line in f)
        return int(info["MemAvailable"].split()[0]) * 1024
    except (OSError, KeyError, ValueError):
        return None


def physics_bytes(mj_model, host_data, nworld: int, nconmax: int, njmax: int) -> tuple[int, int]:
    """(fixed bytes, bytes per world) of ``put_data`` for this model on the current warp device."""
    import mujoco_warp as mjw

    one = _bytes(mjw.put_data(mj_model, host_data, nworld=1, nconmax=nconmax, njmax=njmax), set())
    two = _bytes(mjw.put_data(mj_model, host_data, nworld=2, nconmax=nconmax, njmax=njmax), set())
    per_world = max(two - one, 1)
    return max(one - per_world, 0), per_world


def check_physics_memory(mj_model, host_data, device, nworld: int, nconmax: int, njmax: int) -> None:
    """Refuse ``num_envs=nworld`` if its physics does not fit the device's free memory (see above)."""
    if nworld <= 2:
        return
    free = free_memory(device)
    if free is None:
        return
    fixed, per_world = physics_bytes(mj_model, host_data, nworld, nconmax, njmax)
    need = fixed + nworld * per_world
    if need > free:
        fit = max((free - fixed) // per_world, 0)
        raise ConfigError(f"num_envs={nworld}: the physics alone needs about {readable_size(need)} "
                          f"({readable_size(per_world)} per world with sim.njmax={njmax}, sim.nconmax={nconmax}), "
                          f"but {device} has {readable_size(free)} free; at most about {fit} worlds fit (lower "
                          f"num_envs, or sim.njmax)")
