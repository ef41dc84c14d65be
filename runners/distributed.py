"""Multi-GPU runs: ``torchrun --nproc_per_node=N -m trackrl.run device=cuda ...`` on rsl-rl's own path.

rsl-rl 5.5.1 does the distributed learning itself (``OnPolicyRunner._configure_multi_gpu``): it reads
``WORLD_SIZE``/``RANK``/``LOCAL_RANK``, requires the runner device to be exactly ``cuda:LOCAL_RANK``,
initialises an NCCL process group (NCCL only: there is no CPU/gloo path), broadcasts rank 0's actor
and critic before learning, all-reduces gradients (and the adaptive-KL mean) each update, and disables
TensorBoard and checkpoints on ranks != 0. This module holds the rest, the rank rules of trackrl:

* :class:`RankInfo` (from torchrun's env vars), which :func:`trackrl_core.devices.resolve_device` takes:
  ``device=cuda``/``auto`` becomes ``cuda:LOCAL_RANK`` for the env (warp), PPO and the rank's own Π_h
  copy; ``device=cpu`` or a ``LOCAL_RANK`` without a visible GPU is a :class:`ConfigError`.
* :func:`rank_seed`: rank r seeds env, torch and numpy with ``seed + r * RANK_SEED_STRIDE`` so ranks
  sample different worlds and action noise; rank 0 keeps ``seed`` (a 1-GPU run is unchanged).
  :func:`shared_init` builds the networks from the common ``seed`` on every rank: rsl-rl broadcasts
  only actor/critic (and RND), so e.g. AMP's discriminator, whose gradients are averaged, must start equal.
* :func:`writer_first`: stages 1-2 (and the env build) run on rank 0 first, the other ranks enter the
  block only when rank 0 left it, and then find everything in the artifact cache (nothing is built
  twice, no two ranks write one checkpoint of stage 2). The signal goes through torchrun's rendezvous
  TCP store (``MASTER_ADDR:MASTER_PORT``), not through the process group: that one is created later,
  by rsl-rl's runner, and NCCL's init would time out while rank 0 trains Π_h. If rank 0 fails, torchrun
  stops every rank; the wait's timeout (``TRACKRL_RANK_WAIT_S``, default 6 h) is only a backstop.
* :func:`launch_time` (Hydra resolver ``${launch_time:%Y-...}`` in ``conf/run.yaml``'s ``hydra.run.dir``):
  torchrun starts ranks at slightly different moments, so ``${now:}`` may differ between them; rank 0
  publishes its clock once in the same store and every rank formats that one instant: one run folder.
* rank 0 alone writes artifacts: :func:`is_writer` gates eval/ONNX/run.mcap in ``runners.train`` and
  TensorBoard/checkpoints in ``runners.runner.TrackrlRunner`` (in line with rsl-rl's own gate).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import os
import time
from dataclasses import dataclass
from typing import Iterator, Mapping

import torch

from trackrl_core.errors import ConfigError, TrackrlError

RANK_SEED_STRIDE = 10_007      # far beyond the seed sweeps (seed=0,1,2...): rank 1 of seed 0 != seed 1
WAIT_ENV = "TRACKRL_RANK_WAIT_S"
DEFAULT_WAIT_S = 6 * 3600.0    # rank 0 may have to train Π_h first


@dataclass(frozen=True)
class RankInfo:
    """This process's place in a torchrun launch (1 process: world_size 1, rank 0)."""

    world_size: int = 1
    rank: int = 0          # global rank (RANK)
    local_rank: int = 0    # GPU index on this host (LOCAL_RANK)

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> "RankInfo":
        env = os.environ if environ is None else environ

        def read(name: str, default: str) -> int:
            raw = env.get(name, default)
            try:
                return int(raw)
            except ValueError:
                raise ConfigError(f"environment variable {name}={raw!r}: expected an integer (set by torchrun)") from None

        world = read("WORLD_SIZE", "1")
        if world <= 1:
            return cls()
        info = cls(world_size=world, rank=read("RANK", "0"), local_rank=read("LOCAL_RANK", "0"))
        if not (0 <= info.rank < world and 0 <= info.local_rank < world):
            raise ConfigError(f"RANK={info.rank} / LOCAL_RANK={info.local_rank} must lie in [0, WORLD_SIZE={world})")
        return info

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_writer(self) -> bool:
        return self.rank == 0


def is_writer(info: RankInfo) -> bool:
    """Rank 0 writes run.mcap, ONNX, checkpoints and TensorBoard; the other ranks write nothing."""
    return info.is_writer


def rank_seed(seed: int, info: RankInfo) -> int:
    """The env/torch/numpy seed of this rank: different worlds per rank, rank 0 unchanged (wrapped into
    numpy's 32-bit range: a seed near 2**32 - 1 on rank 7 is still one)."""
    return (int(seed) + RANK_SEED_STRIDE * info.rank) % 2**32


@contextlib.contextmanager
def shared_init(info: RankInfo, seed: int) -> Iterator[None]:
    """Torch draws inside come from ``seed`` on every rank; after it, the rank's own stream again."""
    if not info.distributed:
        yield
        return
    torch.manual_seed(int(seed))
    yield
    torch.manual_seed(rank_seed(seed, info))


# --- coordination through torchrun's rendezvous store ----------------------------------------------

_STORES: dict[tuple, object] = {}
_LAUNCH_TIME: list[float] = []


def wait_seconds() -> float:
    raw = os.environ.get(WAIT_ENV, "")
    try:
        return float(raw) if raw else DEFAULT_WAIT_S
    except ValueError:
        raise ConfigError(f"{WAIT_ENV}={raw!r}: expected seconds") from None


def launch_store(info: RankInfo):
    """A client of torchrun's TCP store (kept for the process's life; torch's own process-group init
    later opens its own). Without torchrun's agent store, rank 0 hosts it multi-tenant on
    ``MASTER_PORT``, which ``init_process_group(init_method="env://")`` then shares."""
    from torch.distributed import TCPStore

    addr, port = os.environ.get("MASTER_ADDR"), os.environ.get("MASTER_PORT")
    if not addr or not port:
        raise ConfigError(f"WORLD_SIZE={info.world_size} but MASTER_ADDR/MASTER_PORT are not set: "
                          f"launch with torchrun --nproc_per_node=N -m trackrl.run ...")
    host_it = os.environ.get("TORCHELASTIC_USE_AGENT_STORE") != "True" and info.rank == 0
    key = (addr, int(port), host_it)
    if key not in _STORES:
        _STORES[key] = TCPStore(addr, int(port), info.world_size, is_master=host_it,
                                timeout=_dt.timedelta(seconds=wait_seconds()), wait_for_workers=False,
                                multi_tenant=True)
    return _STORES[key]


def _attempt() -> str:
    return os.environ.get("TORCHELASTIC_RESTART_COUNT", "0")


@contextlib.contextmanager
def writer_first(info: RankInfo, what: str) -> Iterator[None]:
    """Rank 0 runs the block first; the other ranks run it after rank 0 left it without an error
    (so they find its artifacts in the cache). One process: just the block."""
    if not info.distributed:
        yield
        return
    store = launch_store(info)
    key = f"trackrl/{what}/attempt{_attempt()}"
    if info.is_writer:
        try:
            yield
        except BaseException as e:
            store.set(key, f"error: {type(e).__name__}: {e}")
            raise
        store.set(key, "ok")
        return
    wait = wait_seconds()
    try:
        store.wait([key], _dt.timedelta(seconds=wait))
        verdict = store.get(key).decode()
    except RuntimeError as e:  # DistStoreError: timeout or rank 0's store went away
        raise TrackrlError(f"rank {info.rank}: no word from rank 0 on '{what}' within {wait:.0f} s "
                           f"({WAIT_ENV}; rank 0 builds missing stage-1/2 artifacts first) [{e}]") from e
    if verdict != "ok":
        raise TrackrlError(f"rank {info.rank}: rank 0 failed in '{what}' ({verdict})")
    yield


def launch_time(fmt: str = "%Y-%m-%d_%H-%M-%S") -> str:
    """``datetime.now().strftime(fmt)``, except that under torchrun every rank gets rank 0's instant
    (Hydra resolver ``launch_time``: the same run folder on every rank)."""
    if not _LAUNCH_TIME:
        info = RankInfo.from_env()
        stamp = time.time()
        if info.distributed:
            store = launch_store(info)
            key = f"trackrl/launch_time/attempt{_attempt()}"
            if info.is_writer:
                store.set(key, repr(stamp))
            else:
                try:
                    stamp = float(store.get(key).decode())
                except RuntimeError as e:
                    raise TrackrlError(f"rank {info.rank}: rank 0 did not publish its launch time "
                                       f"within {wait_seconds():.0f} s ({WAIT_ENV}) [{e}]") from e
        _LAUNCH_TIME.append(stamp)
    return _dt.datetime.fromtimestamp(_LAUNCH_TIME[0]).strftime(fmt)


def register_resolvers() -> None:
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("launch_time"):
        OmegaConf.register_new_resolver("launch_time", launch_time)


def shutdown() -> None:
    """Tear down rsl-rl's process group at the end of a run (it never does), so NCCL exits quietly."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()


register_resolvers()
