"""Π_h decoding latency (not a test): the RL loop's decoders side by side, and the ring step vs full recompute.

    python benchmarks/predictor_latency.py                      # CUDA if available, else CPU
    python benchmarks/predictor_latency.py --device cpu --batches 16 64 --steps 3
    python benchmarks/predictor_latency.py --modes --objects 1 --out lat.json   # the decoders table alone
    python benchmarks/predictor_latency.py --train              # + training-step throughput

Decoders table (``--variants``; ms per control step, ``--objects`` slots streamed as the Π_h command
does, ``--decoder-dtype``): a variant is ``ring`` (today's :class:`IncrementalPredictor`, before issue 31)
or ``fused`` (:class:`FusedDecoder`) with options joined by ``+``: ``graph`` (one CUDA graph),
``compile`` (torch.compile, mode default), ``reduce`` (its product-sum attention instead of SDPA), and
``@<backend>`` to force SDPA's kernel (flash, efficient, cudnn, math). Every variant decodes the same
input stream, so each row also gives its max |difference| from the first variant's output (m). A variant
that fails (OOM, a compile error, a refused backend) prints its error; the others still run. ``--out``
writes the rows as JSON (after every row). On CUDA the table is preceded by which SDPA kernels accept
the fused step's attention (bf16, its mask).

Modes table (``--modes``, issue 3; ``--modes`` with no names skips it; fp32 / bf16):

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
import contextlib
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

from predictor.fused import FusedDecoder  # noqa: E402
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
        out = inc.step(kp, clouds, mask, label)
    sync(dev)
    return (time.perf_counter() - t) / steps * 1000, out


DECODERS = ["ring", "ring+graph", "fused", "fused+graph", "fused+graph+compile", "fused+reduce+graph+compile"]
BACKENDS = {"flash": "FLASH_ATTENTION", "efficient": "EFFICIENT_ATTENTION", "cudnn": "CUDNN_ATTENTION", "math": "MATH"}


def parse_variant(v: str):
    """``kind+opt+...[@backend]`` -> (kind, options, backend); SystemExit naming what is known."""
    name, _, backend = v.partition("@")
    kind, *opts = name.split("+")
    allowed = {"ring": {"graph"}, "fused": {"graph", "compile", "reduce"}}.get(kind)
    if allowed is None or set(opts) - allowed or (backend and backend not in BACKENDS):
        raise SystemExit(f"--variants {v}: expected ring[+graph] or fused[+graph][+compile][+reduce], "
                         f"optionally @{'|@'.join(BACKENDS)}")
    return kind, set(opts), backend


def make_decoder(v: str, model, n: int, dev, dtype, objects: int):
    kind, opts, _ = parse_variant(v)
    kw = dict(num_objects=objects, check_labels=False, cuda_graph="graph" in opts)
    if kind == "ring":
        return IncrementalPredictor(model, n, dev, dtype=dtype, **kw)
    return FusedDecoder(model, n, dev, dtype, attention="reduce" if "reduce" in opts else "sdpa",
                        compile="default" if "compile" in opts else None, **kw)


def sdpa_kernel_of(backend: str):
    if not backend:
        return contextlib.nullcontext()
    from torch.nn.attention import SDPBackend, sdpa_kernel

    return sdpa_kernel([getattr(SDPBackend, BACKENDS[backend])])


def sdpa_eligible(cfg: ModelConfig, dev, objects: int) -> dict:
    """Which SDPA kernels accept the fused step's attention (bf16, its additive mask, its layouts)."""
    try:
        from torch.backends import cuda as bc

        n, t, h, d = 1024, objects + 1, cfg.heads, cfg.hidden // cfg.heads
        s = cfg.context * t
        q = torch.zeros(n, t, 3, h, d, device=dev, dtype=torch.bfloat16).permute(2, 0, 3, 1, 4)[0]
        k = torch.zeros(n, h, s, d, device=dev, dtype=torch.bfloat16)
        mask = torch.zeros(n, h, t, s, device=dev, dtype=torch.bfloat16)
        p = bc.SDPAParams(q, k, k, mask, 0.0, False, False)
        out = {}
        for name in ("flash", "efficient", "cudnn"):
            fn = getattr(bc, f"can_use_{name}_attention" if name != "flash" else "can_use_flash_attention", None)
            out[name] = None if fn is None else bool(fn(p, False))
        return out
    except Exception as e:  # noqa: BLE001  (an API that moved between torch versions: say so, go on)
        return {"error": f"{type(e).__name__}: {e}"}


def decoders_table(args, cfg, dev, dtype, batches, steps, info) -> None:
    """The decoders side by side (module docstring): one row per batch, one column per variant."""
    cuda = dev.type == "cuda"
    model = build_model(cfg).eval()
    torch.nn.init.normal_(model.head.weight, std=0.02)   # a non-zero head: the differences can show
    if cuda:
        info["sdpa_eligible"] = sdpa_eligible(cfg, dev, args.objects)
        print(f"SDPA kernels that accept the fused attention (bf16, additive mask): {info['sdpa_eligible']}")
    print(f"decoders, {str(dtype).replace('torch.', '')}, {args.objects} object slot(s) streamed "
          f"({args.objects + 1} tokens/step), ms per control step (max |diff| vs {args.variants[0]} in m):")
    print(f"{'batch':>7s} " + "".join(f"{v:>28s}" for v in args.variants), flush=True)
    for n in batches:
        cells, first = [], None
        for v in args.variants:
            row = {"batch": n, "variant": v}
            try:
                torch._dynamo.reset()   # each compiled variant compiles afresh (no recompile-limit fallbacks)
                with sdpa_kernel_of(parse_variant(v)[2]):
                    dec = make_decoder(v, model, n, dev, dtype, args.objects)
                    row["ms"], out = time_steps(dec, n, dev, steps, 3, args.objects)
                row["graphed"] = bool(getattr(dec, "graphed", False))
                first = out if first is None else first
                row["max_abs_diff_m"] = float((out - first).abs().max())
                cells.append(f"{row['ms']:10.2f} ({row['max_abs_diff_m']:.1e})")
                del dec, out
            except Exception as e:  # noqa: BLE001  (one variant's failure must not cost the others)
                row["error"] = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"[:300]
                cells.append("failed")
                print(f"   {v} at {n}: {row['error']}", flush=True)
            info["rows"].append(row)
            if cuda:
                torch.cuda.empty_cache()
            write_json(args.out, info)
        print(f"{n:7d} " + "".join(f"{c:>28s}" for c in cells), flush=True)


def write_json(out, info: dict) -> None:
    if out is not None:
        tmp = Path(out).with_name(f".{Path(out).name}.tmp")
        tmp.write_text(json.dumps(info, indent=1))
        tmp.replace(out)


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
    ap.add_argument("--modes", nargs="*", default=["cached", "cached-trim", "recompute-L", "recompute-R"])
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--objects", type=int, default=5, help="object slots filled per world")
    ap.add_argument("--tiny", action="store_true", help="the tiny preset instead of the paper model")
    ap.add_argument("--train", action="store_true", help="also time training steps")
    ap.add_argument("--train-batch", type=int, default=64)
    ap.add_argument("--train-window", type=int, default=48, help="DexYCB clips are ~48 steps at 20 Hz")
    ap.add_argument("--profile", nargs="?", const="cached", default=None,
                    help="profile the cached ring step (first batch/dtype), or the decoders-table variant named")
    ap.add_argument("--variants", nargs="*", default=DECODERS, help="the decoders table's columns (none: skip it)")
    ap.add_argument("--decoder-dtype", choices=["fp32", "bf16"], default=None,
                    help="the decoders table's dtype (default bf16 on CUDA, as the Π_h command, fp32 on CPU)")
    ap.add_argument("--out", type=Path, help="write the decoders table's rows as JSON here")
    args = ap.parse_args()
    for v in args.variants + ([args.profile] if args.profile not in (None, "cached") else []):
        parse_variant(v)   # an unknown option fails before anything runs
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
    info = {"device": str(dev), "card": torch.cuda.get_device_name(dev) if cuda else "CPU", "torch": torch.__version__,
            "model": {"layers": cfg.layers, "heads": cfg.heads, "hidden": cfg.hidden, "context": cfg.context},
            "objects": args.objects, "steps": steps, "argv": sys.argv, "rows": []}
    if args.variants:
        ddt = args.decoder_dtype or ("bf16" if cuda else "fp32")
        decoders_table(args, cfg, dev, torch.bfloat16 if ddt == "bf16" else torch.float32, batches, steps, info)
    if args.modes:
        print("modes (issue 3):")
        print(f"{'batch':>7s} {'dtype':>5s} " + "".join(f"{m + ' ms':>16s}" for m in args.modes) + f"{'speed-up vs L':>15s}")
    for n in (batches if args.modes else []):
        for dt in args.dtypes:
            dtype = torch.bfloat16 if dt == "bf16" else torch.float32
            row = {}
            for mode in args.modes:
                try:
                    kw = {"mode": "cached"} if mode == "cached" else \
                        {"mode": "cached", "num_objects": args.objects} if mode == "cached-trim" else {
                        "mode": "recompute", "history": cfg.context if mode == "recompute-L" else cfg.receptive_field}
                    inc = IncrementalPredictor(base, n, dev, dtype=dtype, **kw)
                    row[mode] = time_steps(inc, n, dev, steps, 1 if not cuda else 3, args.objects)[0]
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
        if args.profile == "cached":
            inc = IncrementalPredictor(base, batches[0], dev, dtype=dtype, num_objects=trim)
        else:   # a decoders-table variant, as that table runs it (bf16 on CUDA, --objects slots)
            dtype = torch.bfloat16 if (args.decoder_dtype or ("bf16" if cuda else "fp32")) == "bf16" else torch.float32
            inc, trim = make_decoder(args.profile, base, batches[0], dev, dtype, args.objects), args.objects
        time_steps(inc, batches[0], dev, 2, 3, args.objects)
        acts = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if cuda else [])
        with profile(activities=acts) as prof:
            time_steps(inc, batches[0], dev, 3, 0, args.objects)
        key = "self_cuda_time_total" if cuda else "self_cpu_time_total"
        print(f"profile: {args.profile} step, batch {batches[0]}, {str(dtype).replace('torch.', '')}, "
              f"object slots {trim or cfg.max_objects} (3 steps)")
        print(prof.key_averages().table(sort_by=key, row_limit=14, max_name_column_width=60))
        del inc
    if args.train:
        for bf16 in ([True, False] if cuda else [False]):
            sps = train_throughput(cfg, dev, args.train_batch, args.train_window, 5 if cuda else 2, bf16)
            print(f"training: batch {args.train_batch} x window {args.train_window}, "
                  f"{'bf16 autocast' if bf16 and cuda else 'fp32'}: {sps:.2f} steps/s", flush=True)


if __name__ == "__main__":
    main()
