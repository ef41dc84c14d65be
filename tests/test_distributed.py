"""Multi-GPU rules (runners/distributed.py) on the CPU box: no GPU and no NCCL here.

rsl-rl's own distributed path is NCCL on ``cuda:LOCAL_RANK`` only, so what is checked here is the part
around it: rank info and device resolution (CUDA faked visible), per-rank seeds, the rank-0-first gate
and launch time through a real torchrun rendezvous store (``torchrun`` on CPU, and an in-process
TCPStore), and the writer rules on real 1-iteration CPU runs of ``train`` with rank info injected
(rsl-rl itself then runs single-process: the runner device stays cpu).
"""

from __future__ import annotations

import datetime
import os
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

from runners import distributed
from runners.distributed import RankInfo, rank_seed, writer_first
from trackrl_core.devices import resolve_device
from trackrl_core.errors import ConfigError, TrackrlError
from trackrl_core.stage import compose

torch.set_num_threads(1)
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["reward=task", "num_envs=4", "episode_length=20", "agent.num_steps_per_env=4", "agent.minibatch_size=16",
        "agent.save_interval=1", "agent.algorithm.num_learning_epochs=1", "agent.actor.hidden_dims=[32,32]",
        "agent.critic.hidden_dims=[32,32]", "eval.steps=2", "device=cpu"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def ranks(monkeypatch):
    """Set torchrun's env vars for one simulated rank."""
    for name in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "TORCHELASTIC_USE_AGENT_STORE", "TORCHELASTIC_RESTART_COUNT"):
        monkeypatch.delenv(name, raising=False)

    def set_rank(world, rank, local):
        monkeypatch.setenv("WORLD_SIZE", str(world))
        monkeypatch.setenv("RANK", str(rank))
        monkeypatch.setenv("LOCAL_RANK", str(local))
        return RankInfo.from_env()
    return set_rank


@pytest.fixture
def gpus(monkeypatch):
    """Pretend ``n`` CUDA devices are visible (this box has none)."""
    def visible(n):
        monkeypatch.setattr(torch.cuda, "is_available", lambda: n > 0)
        monkeypatch.setattr(torch.cuda, "device_count", lambda: n)
    return visible


def test_rank_info_from_env(ranks, monkeypatch):
    assert RankInfo.from_env({}) == RankInfo() and not RankInfo().distributed and RankInfo().is_writer
    info = ranks(4, 3, 1)
    assert (info.world_size, info.rank, info.local_rank, info.distributed, info.is_writer) == (4, 3, 1, True, False)
    assert RankInfo.from_env({"WORLD_SIZE": "1", "RANK": "5"}) == RankInfo()     # one process: rank ignored
    with pytest.raises(ConfigError, match="RANK=2 / LOCAL_RANK=0 must lie in"):
        RankInfo.from_env({"WORLD_SIZE": "2", "RANK": "2", "LOCAL_RANK": "0"})
    with pytest.raises(ConfigError, match="WORLD_SIZE='two'"):
        RankInfo.from_env({"WORLD_SIZE": "two"})


def test_device_resolves_to_the_local_rank_gpu(ranks, gpus):
    gpus(2)
    info = ranks(2, 1, 1)
    assert resolve_device("cuda", info) == resolve_device("auto", info) == resolve_device("cuda:1", info) == "cuda:1"
    assert resolve_device("cuda", ranks(4, 2, 0)) == "cuda:0"          # 2 hosts x 2 GPUs: rank 2 is GPU 0 of host 2
    with pytest.raises(ConfigError, match="rank 1 must use cuda:1"):
        resolve_device("cuda:0", info)
    with pytest.raises(ConfigError, match="device=cpu with WORLD_SIZE=2.*NCCL"):
        resolve_device("cpu", info)
    gpus(1)
    with pytest.raises(ConfigError, match="LOCAL_RANK=1 but only 1 GPU"):
        resolve_device("cuda", info)
    gpus(0)
    with pytest.raises(ConfigError, match="CUDA is not available"):
        resolve_device("cuda", info)
    assert resolve_device("auto", RankInfo()) == "cpu" and resolve_device("cpu", RankInfo()) == "cpu"


def test_train_refuses_cpu_under_torchrun_before_any_work(ranks, tmp_path):
    from runners.train import train

    ranks(2, 0, 0)
    with pytest.raises(ConfigError, match="device=cpu with WORLD_SIZE=2"):
        train(compose("run", TINY), run_dir=tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_rank_seeds_differ_and_rank0_keeps_the_seed():
    seeds = [rank_seed(s, RankInfo(8, r, r)) for s in range(10) for r in range(8)]
    assert len(set(seeds)) == len(seeds)                            # no rank of one seed = another seed
    assert [rank_seed(s, RankInfo(8, 0, 0)) for s in range(3)] == [0, 1, 2] == [rank_seed(s, RankInfo()) for s in range(3)]


@pytest.fixture
def store_env(monkeypatch):
    """A rendezvous store on a free port, as torchrun's agent would host (rank 0 hosts here)."""
    port = _free_port()
    monkeypatch.setenv("MASTER_ADDR", "127.0.0.1")
    monkeypatch.setenv("MASTER_PORT", str(port))
    monkeypatch.setenv(distributed.WAIT_ENV, "60")
    master = distributed.launch_store(RankInfo(2, 0, 0))
    return master


def test_writer_first_passes_rank0s_verdict(ranks, store_env, monkeypatch):
    rank0, rank1 = RankInfo(2, 0, 0), RankInfo(2, 1, 1)
    with pytest.raises(ValueError):
        with writer_first(rank0, "broken"):
            raise ValueError("stage 2 ran out of memory")
    assert store_env.get("trackrl/broken/attempt0").decode() == "error: ValueError: stage 2 ran out of memory"
    with pytest.raises(TrackrlError, match="rank 1: rank 0 failed in 'broken'.*out of memory"):
        with writer_first(rank1, "broken"):
            pytest.fail("rank 1 must not enter after rank 0 failed")
    monkeypatch.setenv(distributed.WAIT_ENV, "0.3")
    with pytest.raises(TrackrlError, match="no word from rank 0 on 'silent' within 0 s"):
        with writer_first(rank1, "silent"):
            pass
    entered = []
    with writer_first(RankInfo(), "single"):                         # one process: no store at all
        entered.append(1)
    assert entered == [1]


def test_writer_first_and_launch_time_under_real_torchrun(tmp_path):
    """2 CPU processes under torchrun: rank 1 enters after rank 0 left; both get rank 0's instant."""
    script = tmp_path / "ranks.py"
    script.write_text(textwrap.dedent("""
        import os, sys, time
        from runners.distributed import RankInfo, launch_time, writer_first
        info = RankInfo.from_env()
        stamp = launch_time("%Y-%m-%d_%H-%M-%S.%f")
        if info.rank == 1:
            time.sleep(1.0)            # started later than rank 0, as torchrun's ranks may be
        marker = sys.argv[1]
        with writer_first(info, "upstream"):
            if info.is_writer:
                time.sleep(1.0)
                open(marker, "w").write("built")
            seen = os.path.exists(marker)
        # one file per rank: the two ranks' stdout share one pipe and may interleave mid-line
        open(f"{marker}.rank{info.rank}", "w").write(f"RANK {info.rank} {stamp} {seen}")
    """))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT}
    p = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
                        str(script), str(tmp_path / "marker")], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    rows = sorted(f.read_text().split()[1:] for f in tmp_path.glob("marker.rank*"))
    assert [r[0] for r in rows] == ["0", "1"] and rows[0][1] == rows[1][1]
    assert rows[0][2] == rows[1][2] == "True"                        # rank 1 saw rank 0's file on entering


def test_torchrun_cli_one_run_folder_and_one_line_error(tmp_path):
    """``torchrun -m trackrl.run device=cpu``: the one folder Hydra made for both ranks, the error."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT}
    p = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
                        "-m", "trackrl.run", *TINY], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    out = p.stdout + p.stderr
    assert p.returncode != 0 and "error: device=cpu with WORLD_SIZE=2 (torchrun)" in out
    runs = [d for d in (tmp_path / "outputs" / "run").glob("*/*") if d.is_dir()]
    assert len(runs) == 1, runs        # (its .hydra/ record is gone: a refused first launch removes it)
    stamp = datetime.datetime.strptime(runs[0].name, "%Y-%m-%d_%H-%M-%S")
    assert abs((datetime.datetime.now() - stamp).total_seconds()) < 600


def _files(run_dir):
    return {p.name: p.stat().st_mtime_ns for p in run_dir.iterdir() if not p.name.startswith(".")}


def test_rank1_writes_nothing_resumes_rank0s_checkpoint_and_seeds_its_own_worlds(store_env, monkeypatch, tmp_path):
    """Real 1-iteration CPU runs with rank info injected: rank 0 of 2 writes the run's files; rank 1
    (resuming in the same folder) loads rank 0's checkpoint, trains, and writes nothing."""
    import runners.stage3 as stage3
    import runners.train as train_mod

    # the CPU stand-in for cuda:LOCAL_RANK (rsl-rl runs single-process here: WORLD_SIZE is unset)
    monkeypatch.setattr(train_mod, "resolve_device", lambda device, rank=None: "cpu")
    seen = []
    real_build = stage3.build_env

    def build_env(c, device, predictor=None):
        seen.append((c["seed"], torch.initial_seed(), int(np.random.get_state()[1][0])))
        return real_build(c, device, predictor)
    monkeypatch.setattr(stage3, "build_env", build_env)

    r0 = train_mod.train(compose("run", TINY + ["seed=3", "agent.max_iterations=1"]), run_dir=tmp_path,
                         rank=RankInfo(2, 0, 0))
    assert r0.artifact.exists() and r0.onnx.exists() and (tmp_path / "model_0.pt").exists()
    assert list(tmp_path.glob("events.out.tfevents.*"))
    before = _files(tmp_path)

    r1 = train_mod.train(compose("run", TINY + ["seed=3", "agent.max_iterations=2", "resume=true"]),
                         run_dir=tmp_path, rank=RankInfo(2, 1, 1))
    assert r1.artifact is None and r1.onnx is None and r1.eval == {}
    assert r1.resumed_from == 0 and r1.iterations == 2 and [c["iteration"] for c in r1.curves] == [0, 1]
    assert _files(tmp_path) == before                   # no model_1.pt, TensorBoard file, run.mcap or ONNX
    s1 = 3 + distributed.RANK_SEED_STRIDE
    assert seen == [(3, 3, 3), (s1, s1, s1)]            # env, torch and numpy seeds follow the rank


def test_networks_start_equal_on_every_rank_then_streams_differ():
    from runners.distributed import shared_init

    draws = []
    for info in (RankInfo(2, 0, 0), RankInfo(2, 1, 1)):
        torch.manual_seed(rank_seed(7, info))
        with shared_init(info, 7):
            init = torch.randn(4)                        # e.g. AMP's discriminator, not broadcast by rsl-rl
        draws.append((init, torch.randn(4)))
    assert torch.equal(draws[0][0], draws[1][0]) and not torch.equal(draws[0][1], draws[1][1])
    torch.manual_seed(7)
    with shared_init(RankInfo(), 7):                     # one process: the stream is left alone
        a = torch.randn(4)
    torch.manual_seed(7)
    assert torch.equal(a, torch.randn(4))
