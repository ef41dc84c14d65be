"""Π_h decoding latency (not a test): incremental ring-buffer step vs full recompute, fp32 / bf16.

    python benchmarks/predictor_latency.py                      # CUDA if available, else CPU
    python benchmarks/predictor_latency.py --device cpu --batches 16 64 --steps 3
    python benchmarks/predictor_latency.py --train              # + training-step throughput

Modes per control step (paper-size model unless --tiny):
  cached        IncrementalPredictor: only the new step's tokens, keys/values from the ring of L steps
  recompute-L   full forward over the last L steps (the released code's sliding window; a different,
                uncacheable function - the "116 ms at 16k" reference in docs/reference.md §7)
  recompute-R   full forward over the receptive field R = layers*(L-1)+1 steps (same function as
                cached, the honest exact reference)
  cached-trim   cached, streaming only the ``--objects`` object slots the task has (``num_objects``;
                the same function: padded slots never reach a real token) — what the Π_h command (envs/commands.py) uses
Random weights and inputs (latency does not depend on them). Prints one table; runs only on torch
(no Hydra/MCAP), so it works on a bare GPU machine with ``PYTHONPATH=.``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

from predictor.incremental import IncrementalPredictor  # noqa: E402
from predictor.model import ModelConfig, build_model  # noqa: E402

TINY = dict(context=8, layers=2, heads=2, hidden=64, mlp_ratio=2, pointnet=[32, 64])


def sync(dev):
    if dev.type == "cuda":
        torch.cuda.synchronize()


def time_steps(inc, n, dev, steps, warmup, num_objects):
    g = torch.Generator(device=dev).manual_seed(0)
    kp = torch.randn(n, 5, 3, device=dev, generator=g) * 0.1
    clouds = torch.randn(n, num_objects, 100, 3, device=dev, generator=g) * 0.1
    mask = torch.ones(n, num_objects, dtype=torch.bool, device=dev)
    label = torch.randint(1, 22, (n,), device=dev, generator=g)
    for _ in range(warmup):
        inc.step(kp, clouds, mask, label)
    sync(dev)
    t = time.perf_counter()
    for _ in range(steps):
        inc.step(kp, clouds, mask, label)
    sync(dev)
    return (time.perf_counter() - t) / steps * 1000


def train_throughput(cfg: ModelConfig, dev, batch, window, steps, bf16):
    model = build_model(cfg).to(dev).train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    o = 3  # typical objects per scene
    kp = torch.randn(batch, window, 5, 3, device=dev) * 0.1
    clouds = torch.randn(batch, window, cfg.max_objects, 100, 3, device=dev) * 0.1
    mask = torch.zeros(batch, window, cfg.max_objects, dtype=torch.bool, device=dev)
    mask[..., :o] = True
    label = torch.randint(1, 22, (batch,), device=dev)

    def step():
        with torch.autocast("cuda", dtype=torch.bfloat16, enabled=bf16 and dev.type == "cuda"):
            pred = model(kp, clouds, mask, label)
        loss = (pred.float() - kp).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()

    step()
    sync(dev)
    t = time.perf_counter()
    for _ in range(steps):
        step()
    sync(dev)
    return steps / (time.perf_counter() - t)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--batches", type=int, nargs="+", default=None)
    ap.add_argument("--dtypes", nargs="+", default=["fp32", "bf16"])
    ap.add_argument("--modes", nargs="+", default=["cached", "cached-trim", "recompute-L", "recompute-R"])
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--objects", type=int, default=5, help="object slots filled per world")
    ap.add_argument("--tiny", action="store_true", help="the tiny preset instead of the paper model")
    ap.add_argument("--train", action="store_true", help="also time training steps")
    ap.add_argument("--train-batch", type=int, default=64)
    ap.add_argument("--train-window", type=int, default=48, help="DexYCB clips are ~48 steps at 20 Hz")
    ap.add_argument("--profile", action="store_true", help="profile the cached step (first batch/dtype)")
    args = ap.parse_args()
    dev = torch.device(args.device)
    if dev.type == "cpu":
        torch.set_num_threads(1)
    cuda = dev.type == "cuda"
    batches = args.batches or ([1024, 4096, 16384] if cuda else [16, 64])
    steps = args.steps or (20 if cuda else 3)
    cfg = ModelConfig(**(TINY if args.tiny else {}))
    base = build_model(cfg).eval()
    print(f"device {dev}{' (' + torch.cuda.get_device_name(dev) + ')' if cuda else ''}, torch "
          f"{torch.__version__}, model {cfg.layers}x{cfg.heads}x{cfg.hidden}, L={cfg.context}, "
          f"R={cfg.receptive_field}, {cfg.tokens_per_step} tokens/step, {args.objects} objects x 100 pts, "
          f"{sum(p.numel() for p in base.parameters()) / 1e6:.1f} M params, {steps} timed steps")
    print(f"{'batch':>7s} {'dtype':>5s} " + "".join(f"{m + ' ms':>16s}" for m in args.modes) + f"{'speed-up vs L':>15s}")
    for n in batches:
        for dt in args.dtypes:
            dtype = torch.bfloat16 if dt == "bf16" else torch.float32
            row = {}
            for mode in args.modes:
                try:
                    kw = {"mode": "cached"} if mode == "cached" else \
                        {"mode": "cached", "num_objects": args.objects} if mode == "cached-trim" else {
                        "mode": "recompute", "history": cfg.context if mode == "recompute-L" else cfg.receptive_field}
                    inc = IncrementalPredictor(base, n, dev, dtype=dtype, **kw)
                    row[mode] = time_steps(inc, n, dev, steps, 1 if not cuda else 3, args.objects)
                    del inc
                except torch.OutOfMemoryError:
                    row[mode] = float("nan")
                if cuda:
                    torch.cuda.empty_cache()
            sp = row.get("recompute-L", float("nan")) / row.get("cached", float("nan"))
            sp_txt = f"{sp:14.1f}x" if sp == sp else f"{'-':>15s}"   # needs both cached and recompute-L
            print(f"{n:7d} {dt:>5s} " + "".join(f"{row[m]:16.2f}" for m in args.modes) + sp_txt, flush=True)
    if args.profile:
        from torch.profiler import ProfilerActivity, profile

        dtype = torch.bfloat16 if args.dtypes[0] == "bf16" else torch.float32
        trim = args.objects if "cached-trim" in args.modes else None   # profile what the RL loop runs
        inc = IncrementalPredictor(base, batches[0], dev, dtype=dtype, num_objects=trim)
        time_steps(inc, batches[0], dev, 2, 2, args.objects)
        acts = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if cuda else [])
        with profile(activities=acts) as prof:
            time_steps(inc, batches[0], dev, 3, 0, args.objects)
        key = "self_cuda_time_total" if cuda else "self_cpu_time_total"
        print(f"profile: cached step, batch {batches[0]}, {args.dtypes[0]}, object slots {trim or cfg.max_objects} (3 steps)")
        print(prof.key_averages().table(sort_by=key, row_limit=14, max_name_column_width=60))
        del inc
    if args.train:
        for bf16 in ([True, False] if cuda else [False]):
            sps = train_throughput(cfg, dev, args.train_batch, args.train_window, 5 if cuda else 2, bf16)
            print(f"training: batch {args.train_batch} x window {args.train_window}, "
                  f"{'bf16 autocast' if bf16 and cuda else 'fp32'}: {sps:.2f} steps/s", flush=True)


if __name__ == "__main__":
    main()
