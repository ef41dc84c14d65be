"""Multi-GPU scaling of stage 3 from two run.mcap files: 1 GPU vs N GPUs, same worlds per GPU.

Make the two runs (same config; ``num_envs`` is per GPU, so N GPUs step N x num_envs worlds):

    python -m trackrl.run device=cuda scale=gpu agent.max_iterations=50 hydra.run.dir=outputs/scale/1gpu
    torchrun --standalone --nproc_per_node=2 -m trackrl.run device=cuda scale=gpu \\
        agent.max_iterations=50 hydra.run.dir=outputs/scale/2gpu
    python benchmarks/multi_gpu_scaling.py outputs/scale/1gpu/run.mcap outputs/scale/2gpu/run.mcap

Figures (median over iterations after ``--skip`` warm-up ones, which hold kernel compiles):
``steps_per_s`` = rsl-rl's collection+learning throughput of all ranks (env transitions/s);
``env_steps_per_s`` = world-steps/s of env.step alone (rank 0's worlds, x world_size for all).
Goal: 2 GPUs >= 1.8x the 1-GPU steps_per_s. Not measured yet (no multi-GPU machine was available).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

from trackrl_core.artifacts import Artifact  # noqa: E402


def figures(path: str, skip: int) -> dict:
    art = Artifact(Path(path), stage="run", schema_version=1)
    rows = list(art.messages("/train/iteration"))[skip:]
    if not rows:
        raise SystemExit(f"error: {path}: no iterations after the first {skip} (--skip)")
    summary = next(iter(art.messages("/run/summary")), {})
    world = int(summary.get("world_size", 1))
    env_rates = [r["env_steps_per_s"] for r in rows if r.get("env_steps_per_s")]
    return {"path": path, "world_size": world, "num_envs": int(art.meta.config["num_envs"]),
            "device": summary.get("device"), "iterations": len(rows),
            "steps_per_s": statistics.median(r["steps_per_s"] for r in rows),
            "env_steps_per_s": statistics.median(env_rates) * world if env_rates else float("nan")}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("baseline", help="run.mcap of the 1-GPU run")
    ap.add_argument("scaled", help="run.mcap of the N-GPU (torchrun) run")
    ap.add_argument("--skip", type=int, default=2, help="warm-up iterations left out")
    args = ap.parse_args(argv)
    base, scaled = figures(args.baseline, args.skip), figures(args.scaled, args.skip)
    if base["num_envs"] != scaled["num_envs"]:
        print(f"warning: num_envs per GPU differs ({base['num_envs']} vs {scaled['num_envs']})")
    for f in (base, scaled):
        print(f"{f['world_size']} GPU(s) x {f['num_envs']} worlds on {f['device']}: "
              f"{f['steps_per_s']:.0f} steps/s (rsl-rl), {f['env_steps_per_s']:.0f} env world-steps/s "
              f"[median of {f['iterations']} iterations; {f['path']}]")
    ratio = scaled["steps_per_s"] / base["steps_per_s"]
    ideal = scaled["world_size"] / base["world_size"]
    print(f"speed-up {ratio:.2f}x of an ideal {ideal:.0f}x (efficiency {100 * ratio / ideal:.0f}%); "
          f"goal for 2 GPUs: >= 1.8x -> {'met' if ratio >= 0.9 * ideal else 'NOT met'}")


if __name__ == "__main__":
    main()
