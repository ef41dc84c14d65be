"""Input-keypoint noise vs none (not a test): train Π_h twice and compare one-step error and
closed-loop drift on the validation split (the paper claims noise reduces drift).

    python benchmarks/predictor_noise_ablation.py                          # predictor=tiny, CPU ok
    python benchmarks/predictor_noise_ablation.py predictor=paper device=cuda
    python benchmarks/predictor_noise_ablation.py --sigmas 0,0.003,0.01 predictor.train.epochs=90

Extra arguments are Hydra overrides of ``predictor_train``; artifacts are cached, so a rerun only
prints. Each variant's table and training time are printed, then a one-line summary per variant.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("OMP_NUM_THREADS", "1")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sigmas", default="0,0.003,0.01", help="comma-separated input noise σ values, metres")
    args, overrides = ap.parse_known_args()
    sigmas = [float(x) for x in args.sigmas.split(",")]
    if not any(o.startswith("predictor=") for o in overrides):
        overrides = ["predictor=tiny"] + overrides
    from predictor import predictor_artifact
    from predictor.artifact import metrics
    from trackrl_core.stage import compose

    rows = []
    for sigma in sigmas:
        cfg = compose("predictor_train", overrides + [f"predictor.train.input_noise={sigma}", "progress=false"])
        art = predictor_artifact(cfg)
        m = metrics(art)
        print(f"\n=== input_noise σ = {sigma} m  ({art.path})\n{m['table']}")
        t = m["timing"]
        print(f"training: {t['total_steps']} steps, {t['train_seconds']:.0f} s this run on {t['device']} "
              f"({t['steps_per_second']:.2f} steps/s)")
        one = m["eval"]["one_step_mm"]
        drift = m["eval"]["drift_mm"]["horizons"]
        rows.append((sigma, sum(one["model"]) / 5, {h: sum(v["model"]) / 5 for h, v in drift.items()}))
    print("\nsummary (model, mean over fingertips, mm):")
    for sigma, one, drift in rows:
        print(f"  σ={sigma:<6g} one-step {one:6.2f}   " + "  ".join(f"H={h}: {v:6.2f}" for h, v in drift.items()))


if __name__ == "__main__":
    main()
