"""A learning check without a GPU: does PPO on the real env move the hand where the reward says?

    python benchmarks/learning_check.py                           # dense and ours side by side
    python benchmarks/learning_check.py --rewards dense --minutes 10 --num-envs 128
    python benchmarks/learning_check.py --out /tmp/lc -- robot=xhand agent.algorithm.desired_kl=0.01

Each reward runs as its own ``python -m trackrl.run`` process (one per core on the 2-core box) on
grasp_lift x allegro, CPU, the tiny Π_h (stage 1-2 artifacts are built first if missing), short
episodes, for ``--minutes`` of learning (``agent.max_minutes``: a clean stop). Then the curves of
each run (its ``run.mcap``) are printed, a row every ``--every`` iterations:

``fingertip mm``  closest rewarded fingertip's distance to the target's COM, mean over worlds and
                  steps of the iteration (``Metrics/closest_fingertip_m``)
``track mm``      Π_h prediction error (reward=ours), ``lifted %`` worlds whose target is lifted,
``success``       fraction of the iteration's ended episodes that succeeded,
``return``        mean episode return (reward units after ``reward.scale``), ``V loss``, ``lr``,
                  ``std`` (mean action std).

The gate (issue "make it learn, second push"), per run: the closest fingertip's distance at the
end (mean over the last tenth of the iterations) <= ``--end-mm`` (120) and the farthest excursion
after the first approach <= ``--excursion-mm`` (250). The first approach is the first iteration
that gets halfway from the start (first iteration) to the closest the run ever came; the
excursion is the largest distance of any iteration after it — a policy that reaches the object
and swings away fails it even when it comes back by the end. The last lines print the gate per
run and the exit status is 1 if any run fails it (``--no-gate``: 0 unless a run crashed). Runs
that cannot learn on a 2-core box in minutes (grasping, lifting) are the GPU's; this is the gate
before spending GPU time.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def run_overrides(reward: str, args, out: Path) -> list[str]:
    return [f"reward={reward}", "device=cpu", "predictor=tiny", f"num_envs={args.num_envs}",
            f"episode_length={args.episode_length}", f"seed={args.seed}",
            *([f"agent.max_iterations={args.iterations}"] if args.iterations else
              [f"agent.max_minutes={args.minutes}", "agent.max_iterations=1000000"]),
            "agent.save_interval=1000000", f"agent.minibatch_size={args.minibatch}", "eval.steps=0",
            f"hydra.run.dir={out / reward}", *args.overrides]


def needs_predictor(reward: str, overrides: list[str]) -> bool:
    from runners.stage3 import needs_pi_h
    from trackrl_core.stage import compose, to_dict

    return needs_pi_h(to_dict(compose("run", [f"reward={reward}", *overrides]))["reward"])


def curves_of(run_dir: Path) -> list[dict]:
    """A run's per-iteration curves: its run.mcap's, or (a run still training, or stopped) its newest
    checkpoint's."""
    from runners.runner import newest_loadable_checkpoint
    from trackrl_core.artifacts import Artifact

    if (run_dir / "run.mcap").exists():
        return list(Artifact(run_dir / "run.mcap").messages("/train/iteration"))
    found = newest_loadable_checkpoint(run_dir)
    return [] if found is None else list((found[2].get("infos") or {}).get("curves", []))


def _get(row: dict, key: str) -> float:
    v = row.get("log", {}).get(key)
    return float("nan") if v is None else float(v)


def swing(dist_mm: list[float]) -> dict:
    """Start, best, first approach, farthest excursion after it and end (last tenth) of a fingertip curve."""
    d = np.asarray(dist_mm, dtype=float)
    finite = np.flatnonzero(np.isfinite(d))
    if not finite.size:   # no distance at all: every figure NaN, so the gate fails
        return {"start": np.nan, "best": np.nan, "approach_it": 0, "excursion": np.nan, "end": np.nan}
    # the start is the first iteration that measured a distance: a NaN first row (no episode data yet)
    # would make the halfway mark NaN, no iteration reach it, and the excursion only the last row
    start, best = d[finite[0]], np.nanmin(d)
    half = start - 0.5 * (start - best)
    approach = int(np.argmax(d <= half)) if np.any(d <= half) else len(d) - 1
    k = max(1, len(d) // 10)
    return {"start": start, "best": best, "approach_it": approach, "excursion": np.nanmax(d[approach:]),
            "end": float(np.nanmean(d[-k:]))}


def table(name: str, rows: list[dict], every: int) -> tuple[str, dict]:
    head = (f"{'it':>5} {'steps':>8} {'min':>5} {'fingertip mm':>12} {'track mm':>8} {'lifted %':>8} "
            f"{'success':>7} {'return':>9} {'V loss':>8} {'lr':>8} {'std':>5}")
    lines = [f"== {name}: {len(rows)} iterations", head]
    t0 = 0.0
    for i, r in enumerate(rows):
        t0 += r["collect_s"] + r["learn_s"]
        if i % every and i != len(rows) - 1:
            continue
        succ = r.get("success_rate")
        lines.append(f"{r['iteration']:>5} {r['agent_steps']:>8} {t0 / 60:>5.1f} "
                     f"{1000 * _get(r, 'Metrics/closest_fingertip_m'):>12.1f} {_get(r, '/track/pred_err_mm'):>8.1f} "
                     f"{100 * _get(r, 'Metrics/lifted'):>8.1f} {'-' if succ is None else f'{succ:.2f}':>7} "
                     f"{r.get('mean_return', float('nan')):>9.3g} {r['loss'].get('value', float('nan')):>8.3g} "
                     f"{r['learning_rate']:>8.2g} {r['action_std']:>5.2f}")
    k = max(1, len(rows) // 10)   # first and last tenth of the run
    first = lambda key: np.nanmean([_get(r, key) for r in rows[:k]])
    last = lambda key: np.nanmean([_get(r, key) for r in rows[-k:]])
    fd0, fd1 = first("Metrics/closest_fingertip_m"), last("Metrics/closest_fingertip_m")
    tr0, tr1 = first("/track/pred_err_mm"), last("/track/pred_err_mm")
    summary = {"fingertip_mm": (1000 * fd0, 1000 * fd1), "fingertip_drop": 1 - fd1 / fd0,
               "track_mm": (tr0, tr1), "iterations": len(rows), "agent_steps": rows[-1]["agent_steps"] if rows else 0}
    change = 100 * summary["fingertip_drop"]
    lines.append(f"   first/last tenth: fingertip {1000 * fd0:.1f} -> {1000 * fd1:.1f} mm "
                 f"({abs(change):.0f} % {'lower' if change >= 0 else 'higher'}); Π_h error {tr0:.1f} -> {tr1:.1f} mm")
    sw = swing([1000 * _get(r, "Metrics/closest_fingertip_m") for r in rows]) if rows else None
    summary["swing"] = sw
    if sw:
        lines.append(f"   swing: start {sw['start']:.0f} -> best {sw['best']:.0f} mm; first approach at it. "
                     f"{sw['approach_it']}, farthest after it {sw['excursion']:.0f} mm; end {sw['end']:.0f} mm")
    return "\n".join(lines), summary


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rewards", default="dense,ours")
    p.add_argument("--num-envs", type=int, default=128)
    p.add_argument("--episode-length", type=int, default=200)
    p.add_argument("--minutes", type=float, default=6.0, help="learning minutes per run (runs are parallel)")
    p.add_argument("--iterations", type=int, default=0,
                   help="a fixed iteration count instead of --minutes (comparisons on a loaded box)")
    p.add_argument("--minibatch", type=int, default=640)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--every", type=int, default=10, help="print a row every this many iterations")
    p.add_argument("--end-mm", type=float, default=120.0, help="gate: closest fingertip at the end <= this")
    p.add_argument("--excursion-mm", type=float, default=250.0, help="gate: farthest after the first approach <= this")
    p.add_argument("--no-gate", action="store_true", help="exit 0 whatever the gate says (diagnostic runs)")
    p.add_argument("--out", default=str(ROOT / "outputs" / "learning_check" / time.strftime("%Y-%m-%d_%H-%M-%S")))
    p.add_argument("overrides", nargs="*", help="extra Hydra overrides for every run (after --)")
    p.add_argument("--report", default=None, metavar="DIR",
                   help="only print the tables and gate of the run folders DIR/<name> (names: --rewards)")
    args = p.parse_args(argv)
    if args.report:
        return report(Path(args.report), [r for r in args.rewards.split(",") if r], args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    rewards = [r for r in args.rewards.split(",") if r]
    # stages 1-2 once, before the parallel runs (two processes must not build one artifact twice)
    if any(needs_predictor(r, args.overrides) for r in rewards):
        subprocess.run([sys.executable, "-m", "predictor.train", "predictor=tiny", "device=cpu",
                        "progress=false", *[o for o in args.overrides if o.split("=")[0].lstrip("+").startswith(
                            ("predictor", "source", "preprocess", "artifacts_dir"))]],
                       cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL)
    started = time.time()
    procs = {}
    for r in rewards:
        log = open(out / f"{r}.log", "w")
        procs[r] = (subprocess.Popen([sys.executable, "-m", "trackrl.run", *run_overrides(r, args, out)],
                                     cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT), log)
    failed = []
    for r, (proc, log) in procs.items():
        if proc.wait() != 0:
            failed.append(r)
        log.close()
    print(f"[learning_check] {len(rewards)} runs in {(time.time() - started) / 60:.1f} min wall; "
          f"folders under {out}")
    return report(out, rewards, args, failed)


def report(out: Path, names: list[str], args, failed=()) -> int:
    """Print each run's table and gate; 1 if a run crashed or (without --no-gate) failed the gate."""
    gate_failed = []
    for r in names:
        if r in failed:
            print(f"== {r}: FAILED, see {out / (r + '.log')}")
            print("".join(open(out / f"{r}.log").readlines()[-15:]))
            continue
        text, summary = table(f"{r}", curves_of(out / r), args.every)
        print(text)
        sw = summary["swing"]
        ok = sw is not None and sw["end"] <= args.end_mm and sw["excursion"] <= args.excursion_mm
        if not ok:
            gate_failed.append(r)
        print(f"   gate (end <= {args.end_mm:.0f} mm, excursion <= {args.excursion_mm:.0f} mm): "
              f"{'pass' if ok else 'FAIL'}")
    return 1 if failed or (gate_failed and not args.no_gate) else 0


if __name__ == "__main__":
    raise SystemExit(main())
