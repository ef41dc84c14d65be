"""Stage-3 speed end to end: PPO iterations of the real run broken down into their parts, variants
side by side in one process on one device.

    python benchmarks/e2e_speed.py --device cuda --num-envs 16384 --predictor random-paper scale=gpu
    python benchmarks/e2e_speed.py --device cpu --num-envs 8 --iterations 1 --predictor random-tiny \\
        --variants before,default agent.num_steps_per_env=4

Each variant builds the pieces of ``runners.train`` (``runners.stage3.build_stage3``: TrackEnv with
its Π_h command, InstrumentedEnv, rsl-rl runner) and runs ``runner.learn``: ``--warmup`` iterations (kernel
compiles, graph capture, torch.compile), then ``--iterations`` without timers (the end-to-end agent
steps/s), then ``--iterations`` with timers (the breakdown), then with ``--sync-debug`` (CUDA) one
rollout under ``torch.cuda.set_sync_debug_mode`` that lists every host sync of the step loop, then
for the variants named by ``--profile`` one iteration under torch.profiler (``e2e_profile.py``).

Parts of an iteration (timers synchronise the device at every boundary; exclusive times):
``physics`` the captured mujoco-warp steps; ``env`` the rest of env.step and its wrapper
(observations, rewards, resets, NaN checks); ``pi_h`` Π_h's incremental decode; ``policy`` the
actor/critic forward and sampling (``alg.act``); ``storage`` rollout storage and the logger's
per-step bookkeeping; ``returns`` GAE; ``update`` the PPO update; ``other`` the remainder
(rsl-rl's loop, its NaN check, logging). Shares are of the timed iteration; with timers on, a
prefetched Π_h cannot overlap, so the overlap shows in the end-to-end figure only.

A variant is options joined by ``+`` (``benchmarks/e2e_variants.py`` lists them: the step loop's,
the PPO update's, sample reuse); a variant that fails (an OOM, a compile error) prints its error and
the others still run; ``--budget-s`` skips the variants that would start after it. ``--predictor``: a
predictor.mcap path, a predictor preset (the stage-2 cache; trained if missing) or
``random-<preset>`` (that architecture with random weights: speed only). Extra arguments are Hydra
overrides of the run config for every variant (``num_envs`` and ``device`` come from the flags).
After the first variant with ``graph`` on CUDA, the graph decoder's outputs are compared with the
eager decoder's on a random stream with a partial reset (float32 and bfloat16, max |diff| printed).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import gc
import json
import os
import sys
import tempfile
import time
import traceback
import warnings
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere
os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

from runners.distributed import RankInfo  # noqa: E402
from runners.stage3 import build_stage3  # noqa: E402
from trackrl_core.devices import resolve_device  # noqa: E402
from trackrl_core.stage import compose, setup_torch, to_dict  # noqa: E402

from benchmarks.e2e_profile import SCOPE, IterationProfile, print_profile  # noqa: E402
from benchmarks.e2e_variants import LADDER, OPTIONS, predictor_overrides, variant_overrides  # noqa: E402,F401

PARTS = {"physics": "physics", "env": "env (obs, rewards, resets)", "pi_h": "Π_h decode",
         "policy": "policy inference", "storage": "rollout storage", "returns": "returns (GAE)",
         "update": "PPO update", "other": "other (loop, logging)"}
STEP_PARTS = ("physics", "env", "pi_h", "policy", "storage")


class Timers:
    """Wraps bound methods of live objects; while ``on``, each call is timed between device syncs.
    Exclusive time: a call's time minus that of the timed calls inside it."""

    def __init__(self, device: str) -> None:
        self.on = False
        self.scopes = False   # (--profile) name the parts for the profiler instead of timing them
        self._cuda = device.startswith("cuda")
        self.total: dict[str, float] = defaultdict(float)
        self._inner: dict[str, float] = defaultdict(float)
        self._stack: list[str] = []

    def sync(self) -> None:
        if self._cuda:
            torch.cuda.synchronize()

    def wrap(self, obj, attr: str, name) -> None:
        fn = getattr(obj, attr)

        def timed(*args, **kwargs):
            key = name(*args) if callable(name) else name
            if key is not None and self.scopes:
                with torch.profiler.record_function(SCOPE + key):
                    return fn(*args, **kwargs)
            if not self.on or key is None:
                return fn(*args, **kwargs)
            self.sync()
            start = time.perf_counter()
            self._stack.append(key)
            try:
                return fn(*args, **kwargs)
            finally:
                self.sync()
                dt = time.perf_counter() - start
                self._stack.pop()
                self.total[key] += dt
                if self._stack:
                    self._inner[self._stack[-1]] += dt

        setattr(obj, attr, timed)   # on the instance: the class and other instances stay as they are

    def reset(self) -> None:
        self.total.clear()
        self._inner.clear()

    def exclusive(self) -> dict[str, float]:
        return {k: self.total[k] - self._inner[k] for k in self.total}


def instrument(b, timers: Timers) -> None:
    env, runner = b.env, b.runner
    timers.wrap(env, "_launch", lambda graph, fallback: "physics" if fallback == env._physics else None)
    timers.wrap(env, "step", "env_step")
    timers.wrap(b.ienv, "step", "env_wrapper")
    if b.pi_h is not None:
        timers.wrap(b.pi_h.decoder, "step", "pi_h")
    timers.wrap(runner.alg, "act", "policy")
    timers.wrap(runner.alg, "process_env_step", "storage")
    timers.wrap(runner.logger, "process_env_step", "storage_log")
    timers.wrap(runner.alg, "compute_returns", "returns")
    timers.wrap(runner.alg, "update", "update")


def sync_sites(records, steps: int) -> list[dict]:
    """Host syncs that torch's sync-debug mode reported, per control step, by source line."""
    count = defaultdict(int)
    for w in records:
        count[f"{Path(w.filename).name}:{w.lineno}"] += 1
    return [{"site": k, "per_step": v / steps} for k, v in sorted(count.items(), key=lambda kv: -kv[1])]


def run_variant(name: str, base: list[str], args, run_dir: Path, graph_check: bool = False) -> dict:
    c = to_dict(compose("run", base + variant_overrides(name)))
    # each variant's models are new instances of the same classes: without a reset, torch.compile's
    # per-code-object recompile limit fills up over the variants and later ones would silently run eager
    torch._dynamo.reset()
    device = resolve_device(str(c["device"]), RankInfo.from_env())
    setup_torch(device)
    print(f"[e2e_speed] {name}: building ...", flush=True)
    run_dir.mkdir(parents=True, exist_ok=True)
    quiet = open(run_dir / "console.log", "w") if not args.verbose else None   # rsl-rl's per-iteration print
    out = contextlib.redirect_stdout(quiet) if quiet else contextlib.nullcontext()
    t0 = time.perf_counter()
    with out:
        b = build_stage3(c, run_dir, RankInfo.from_env(), device)
    build_s = time.perf_counter() - t0
    runner, steps = b.runner, int(b.agent["num_steps_per_env"])
    timers = Timers(device)
    instrument(b, timers)
    w, n = args.warmup, args.iterations
    n_debug = 1 if args.sync_debug and device.startswith("cuda") else 0
    total = w + 2 * n + n_debug + (1 if name in args.profile.split(",") else 0)
    plain, timed, debug = [], [], []
    state = {"it": 0, "t": 0.0, "records": None, "catch": None, "profile": {}}
    prof = IterationProfile(device)
    learn_returns = runner.alg.compute_returns

    def mode(it: int) -> str:
        return ("warmup" if it < w else "plain" if it < w + n else "timed" if it < w + 2 * n
                else "debug" if it < w + 2 * n + n_debug else "profile")

    def begin(it: int) -> None:   # the device is synchronised here (end of the previous iteration)
        timers.on = mode(it) == "timed"
        timers.reset()
        if mode(it) == "debug":
            state["catch"] = warnings.catch_warnings(record=True)
            state["records"] = state["catch"].__enter__()
            warnings.simplefilter("always")
            torch.cuda.set_sync_debug_mode("warn")
        timers.scopes = mode(it) == "profile"
        if timers.scopes:
            prof.start()
        state["t"] = time.perf_counter()

    def end_debug() -> None:
        if state["catch"] is not None:
            torch.cuda.set_sync_debug_mode(0)
            state["catch"].__exit__(None, None, None)
            state["catch"] = None
            debug.extend(sync_sites(state["records"], steps))

    def returns(obs):   # the step loop of a sync-debug iteration ends here
        end_debug()
        return learn_returns(obs)

    runner.alg.compute_returns = returns
    log = runner.logger.log

    def logged(it, *a, **k):
        log(it, *a, **k)
        timers.sync()
        wall, m = time.perf_counter() - state["t"], mode(state["it"])
        if m == "plain":
            plain.append(wall)
        elif m == "timed":
            timed.append({"wall": wall, **timers.exclusive()})
        elif m == "profile":
            state["profile"] = prof.stop()
        state["it"] += 1
        if state["it"] < total:
            begin(state["it"])

    runner.logger.log = logged
    begin(0)
    try:
        with out:
            runner.learn(total, init_at_random_ep_len=bool(b.agent.get("init_at_random_ep_len", False)))
    finally:
        end_debug()
        prof.stop()
        if quiet:
            quiet.close()
    per_iter = steps * b.env.num_envs
    mean = lambda xs: sum(xs) / len(xs)
    parts_s = {}
    for key, src in (("physics", ["physics"]), ("env", ["env_step", "env_wrapper"]), ("pi_h", ["pi_h"]),
                     ("policy", ["policy"]), ("storage", ["storage", "storage_log"]),
                     ("returns", ["returns"]), ("update", ["update"])):
        parts_s[key] = mean([sum(r.get(s, 0.0) for s in src) for r in timed])
    timed_wall = mean([r["wall"] for r in timed])
    parts_s["other"] = timed_wall - sum(parts_s.values())
    curves = runner.curves
    result = {
        "variant": name, "overrides": variant_overrides(name), "build_s": build_s,
        "num_envs": b.env.num_envs, "steps_per_env": steps,
        "num_mini_batches": int(runner.alg.num_mini_batches), "epochs": int(runner.alg.num_learning_epochs),
        "update": update_setup(runner.alg), "iteration_s": mean(plain),
        "agent_steps_per_s": per_iter / mean(plain), "timed_iteration_s": timed_wall,
        "ms_per_iteration": {k: 1e3 * v for k, v in parts_s.items()},
        "share": {k: v / timed_wall for k, v in parts_s.items()},
        "env_steps_per_s": [r.get("env_steps_per_s") for r in curves[w:w + n]],
        "losses": [r["loss"] for r in curves], "mean_returns": [r.get("mean_return") for r in curves],
        "pi_h_graphed": bool(b.pi_h is not None and b.pi_h.decoder.graphed),
        "sync_sites": debug, "profile": state["profile"],
    }
    if b.pi_h is not None:
        result["pi_h_decoder"] = type(b.pi_h.decoder).__name__
    if graph_check and b.pi_h is not None and b.pi_h.decoder.cuda_graph:
        result["graph_check"] = check_pi_h_graph(str(b.predictor.path), b.env.num_envs,
                                                 int(b.env.object_clouds.shape[1]), device, c["speed"])
    close = getattr(b.env, "close", None)
    if callable(close):
        close()
    return result


def update_setup(alg) -> dict:
    """What the PPO update ran with (the speed options as the built objects have them)."""
    opt = alg.optimizer
    return {"optimizer": type(opt).__name__, "fused": bool(opt.defaults.get("fused")),
            "bf16": bool(alg.use_mixed_precision), "compiled": type(alg.actor).__name__ == "OptimizedModule",
            "pool_first": any(getattr(m, "pool_first", False) for m in alg._raw_actor.modules()),
            "shared_pointnet": getattr(alg._raw_critic, "encoders", 0) is getattr(alg._raw_actor, "encoders", 1)}


def check_pi_h_graph(artifact: str, num_envs: int, num_objects: int, device: str, speed: dict | None = None) -> dict:
    """Eager vs CUDA-graph decoder (of the variant's ``speed.pi_h_decoder``, attention and compile) on the
    same random stream (with a partial reset): max |diff| (m)."""
    from predictor import FusedDecoder, IncrementalPredictor, load_predictor

    speed = speed or {}
    model = load_predictor(artifact, device)
    n, p, L = min(num_envs, 2048), model.cfg.num_points, model.cfg.context
    if speed.get("pi_h_decoder", "ring") == "fused":
        make = lambda dtype, **kw: FusedDecoder(model, n, device, dtype, num_objects=num_objects, attention=str(
            speed.get("pi_h_attention", "sdpa")), compile=speed.get("pi_h_compile"), **kw)
    else:
        make = lambda dtype, **kw: IncrementalPredictor(model, n, device, dtype, num_objects=num_objects, **kw)
    out = {}
    for dtype in (torch.float32, torch.bfloat16):
        eager = make(dtype)
        graph = make(dtype, cuda_graph=True)
        g = torch.Generator(device=device).manual_seed(0)
        label = torch.randint(1, 22, (n,), device=device, generator=g)
        diff = 0.0
        for t in range(2 * L + 3):
            if t == L:
                ids = torch.arange(0, n, 3, device=device)
                eager.reset(ids)
                graph.reset(ids)
            kp = torch.randn(n, 5, 3, device=device, generator=g) * 0.1
            clouds = torch.randn(n, num_objects, p, 3, device=device, generator=g) * 0.1
            mask = torch.ones(n, num_objects, dtype=torch.bool, device=device)
            diff = max(diff, float((eager.step(kp, clouds, mask, label) - graph.step(kp, clouds, mask, label)).abs().max()))
        out[str(dtype).replace("torch.", "")] = {"max_abs_diff_m": diff, "graphed": graph.graphed}
        del eager, graph
    return out


def fmt_rate(x: float) -> str:
    return f"{x / 1e3:.1f}k" if x >= 1e3 else f"{x:.0f}"


def print_variant(r: dict) -> None:
    print(f"\n== {r['variant']}  ({' '.join(r['overrides']) or 'config as is'})  build {r['build_s']:.0f} s, "
          f"{r['epochs']} epochs x {r['num_mini_batches']} minibatches, Π_h {r.get('pi_h_decoder', '-')} graphed: "
          f"{r['pi_h_graphed']}, "
          f"update: {', '.join(k for k, v in r['update'].items() if v is True) or 'plain'}")
    print(f"   end to end (no timers): {r['iteration_s']:.3f} s/iteration = {fmt_rate(r['agent_steps_per_s'])} "
          f"agent steps/s; with timers {r['timed_iteration_s']:.3f} s")
    print(f"   {'part':<28}{'ms/iter':>10}{'ms/step':>10}{'share':>8}")
    for k, label in PARTS.items():
        ms = r["ms_per_iteration"][k]
        per_step = f"{ms / r['steps_per_env']:10.2f}" if k in STEP_PARTS else f"{'':>10}"
        print(f"   {label:<28}{ms:10.1f}{per_step}{100 * r['share'][k]:7.1f}%")
    for dt, v in r.get("graph_check", {}).items():
        print(f"   Π_h CUDA graph vs eager decoder ({dt}): max |diff| {v['max_abs_diff_m']:.3g} m (graphed: {v['graphed']})")
    for s in r["sync_sites"]:
        print(f"   host sync per control step: {s['per_step']:.2f} at {s['site']}")
    print_profile(r["profile"])


def print_summary(results: list[dict], header: str) -> None:
    print(f"\n{header}")
    cols = "".join(f"{k:>8}" for k in PARTS)
    print(f"{'variant':<40}{'steps/s':>9}{'x first':>8}{'iter s':>8} |{cols} | Π_h ms/step")
    first = next((r["agent_steps_per_s"] for r in results if "error" not in r), None)
    for r in results:
        if "error" in r:
            print(f"{r['variant']:<40} failed: {r['error']}")
            continue
        shares = "".join(f"{100 * r['share'][k]:7.1f}%" for k in PARTS)
        print(f"{r['variant']:<40}{fmt_rate(r['agent_steps_per_s']):>9}{r['agent_steps_per_s'] / first:8.2f}"
              f"{r['iteration_s']:8.3f} |{shares} | {r['ms_per_iteration']['pi_h'] / r['steps_per_env']:.2f}")


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--num-envs", type=int, default=16384)
    p.add_argument("--iterations", type=int, default=3, help="iterations without timers, and again with them")
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--predictor", default="random-paper", help="predictor.mcap path | preset | random-<preset>")
    p.add_argument("--variants", default=",".join(LADDER))
    p.add_argument("--sync-debug", action=argparse.BooleanOptionalAction, default=True,
                   help="(CUDA) list the host syncs of one rollout's step loop")
    p.add_argument("--out", type=Path, help="write the results as JSON here (after every variant)")
    p.add_argument("--profile", default="", help="variants (comma-separated) that run one more iteration "
                   "under torch.profiler: each part's top ops by device time")
    p.add_argument("--budget-s", type=float, help="start no variant after this many seconds (they are skipped)")
    p.add_argument("--verbose", action="store_true", help="show rsl-rl's console log (else <tmp>/<variant>/console.log)")
    p.add_argument("overrides", nargs="*", help="Hydra overrides of the run config (e.g. scale=gpu task=cabinet)")
    args = p.parse_args(argv)
    if args.iterations < 1 or args.warmup < 0:
        raise SystemExit("--iterations must be >= 1 and --warmup >= 0")
    variants = [v for v in args.variants.split(",") if v]
    for v in variants:
        variant_overrides(v)   # unknown options fail here, before any build
    if set(filter(None, args.profile.split(","))) - set(variants):
        raise SystemExit(f"--profile {args.profile}: name variants of --variants ({args.variants})")
    work = Path(tempfile.mkdtemp(prefix="e2e_speed_"))
    pred, pred_text = predictor_overrides(args.predictor, work)
    base = [*args.overrides, *pred, f"num_envs={args.num_envs}", f"device={args.device}",
            "eval.steps=0", "agent.save_interval=1000000", "agent.max_minutes=null"]
    c = to_dict(compose("run", base))
    dev_name = torch.cuda.get_device_name(0) if args.device.startswith("cuda") else "CPU"
    header = (f"e2e_speed {datetime.date.today()}: {c['task']['name']} x {c['robot']['name']}, "
              f"{args.num_envs} worlds x {c['agent']['num_steps_per_env']} steps/iteration, {args.device} "
              f"({dev_name}), torch {torch.__version__}, Π_h {pred_text}, {args.iterations} iterations "
              f"(+{args.warmup} warm-up) per mode; shares of the timed iteration")
    print(header, flush=True)
    info = {"header": header, "argv": sys.argv if argv is None else argv, "results": []}
    started = time.perf_counter()
    for v in variants:
        if args.budget_s is not None and time.perf_counter() - started > args.budget_s:
            info["results"].append({"variant": v, "error": f"skipped: --budget-s {args.budget_s:g} reached"})
            continue
        try:
            r = run_variant(v, base, args, work / v, graph_check=not any("graph_check" in x for x in info["results"]))
            print_variant(r)
        except Exception as e:  # one variant's failure must not cost the others (one card, few minutes)
            traceback.print_exc()
            r = {"variant": v, "error": f"{type(e).__name__}: {e}"}
        info["results"].append(r)
        gc.collect()
        if args.device.startswith("cuda"):
            torch.cuda.empty_cache()
        write_json(args.out, info)   # a run cut off by a timeout keeps the variants it finished
    print_summary(info["results"], header)
    if args.out:
        print(f"wrote {args.out}")
    return info["results"]


def write_json(out: Path | None, info: dict) -> None:
    if out is not None:
        tmp = out.with_name(f".{out.name}.tmp")
        tmp.write_text(json.dumps(info, indent=1, default=str))
        tmp.replace(out)


if __name__ == "__main__":
    main()
