"""The one device resolver: a config's ``device`` value -> the torch/warp device of this process.

    resolve_device("auto")            # "cuda" when torch sees a GPU, else "cpu"
    resolve_device("cuda:1")          # checked: CUDA is there and has a GPU 1
    resolve_device("cuda", rank)      # under torchrun: "cuda:LOCAL_RANK" (rank: runners.distributed.RankInfo)

``rank`` is anything with ``world_size``, ``rank`` and ``local_rank`` (torchrun's WORLD_SIZE, RANK,
LOCAL_RANK); None or a world of one is a single process. rsl-rl's multi-GPU training is NCCL on CUDA
and requires each rank's device to be exactly ``cuda:LOCAL_RANK``. Every stage (Π_h training, the
env's warp device, PPO) resolves its device here; a bad value is one :class:`ConfigError`.
"""

from __future__ import annotations

import os

import torch

from trackrl_core.errors import ConfigError

CHOICES = "'auto', 'cpu', 'cuda' or 'cuda:N'"


def _index(device: str) -> int | None:
    if device == "cuda":
        return None
    head, _, tail = device.partition(":")
    if head != "cuda" or not tail.isdigit():
        raise ConfigError(f"device={device!r} is not a device; use {CHOICES}")
    return int(tail)


def resolve_device(device, rank=None) -> str:
    """``auto`` | ``cpu`` | ``cuda`` | ``cuda:N`` -> this process's device (see the module docstring)."""
    device = str(device)
    if rank is not None and int(rank.world_size) > 1:
        return _rank_device(device, rank)
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cpu":
        return device
    index = _index(device)
    if not torch.cuda.is_available():
        raise ConfigError(f"device={device}: CUDA is not available on this machine (use device=cpu or auto)")
    if index is not None and index >= torch.cuda.device_count():
        raise ConfigError(f"device={device}: only {torch.cuda.device_count()} CUDA device(s) here")
    return device


def _rank_device(device: str, rank) -> str:
    where = f"WORLD_SIZE={rank.world_size} (torchrun)"
    if not device.startswith("cuda") and device != "auto":
        raise ConfigError(f"device={device} with {where}: rsl-rl's multi-GPU training is NCCL on CUDA only; "
                          f"use device=cuda (each rank takes cuda:LOCAL_RANK), or run one process without torchrun")
    if not torch.cuda.is_available():
        raise ConfigError(f"device={device} with {where}: CUDA is not available on this machine")
    visible = torch.cuda.device_count()
    if rank.local_rank >= visible:
        raise ConfigError(f"LOCAL_RANK={rank.local_rank} but only {visible} GPU(s) are visible "
                          f"(CUDA_VISIBLE_DEVICES={os.environ.get('CUDA_VISIBLE_DEVICES', 'unset')}): "
                          f"use --nproc_per_node <= {visible}")
    own = f"cuda:{rank.local_rank}"
    if device not in ("cuda", "auto", own):
        raise ConfigError(f"device={device} with {where}: rank {rank.rank} must use {own} (rsl-rl requires "
                          f"cuda:LOCAL_RANK); give device=cuda")
    return own
