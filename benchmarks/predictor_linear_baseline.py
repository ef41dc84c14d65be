"""A linear autoregressive next-fingertip predictor (not a test): what one-step error the data allow,
and what training-time input noise costs on clean validation inputs.

    python benchmarks/predictor_linear_baseline.py                   # stage-1 defaults (synthetic)
    python benchmarks/predictor_linear_baseline.py --lags 8 --sigmas 0,0.001,0.003,0.01 source=dexycb

The model is ``predictor.evaluate.fit_linear_ar`` (the ``linear_ar`` row of every stage-2
evaluation table): x̂_{t+1} = x_t + Σ_j w_j (x_{t-j} - x_t), j = 1..lags-1, one weight per lag shared by
all fingertips and axes, least squares on the training split with Gaussian noise σ added to its
inputs (5 noisy copies), scored on the clean validation split from step ``lags`` on (mean Euclidean
error over the five fingertips, mm), next to constant position and constant velocity on the same steps. Extra arguments are Hydra overrides
of ``predictor_train`` (its source/preprocess groups pick the stage-1 artifact, built if missing).

Measured 2026-12-13, CPU box, synthetic default, 8 lags: σ 0 → 3.32 mm, 1 mm → 3.40, 3 mm → 4.46,
1 cm → 8.50; constant velocity 4.06 on the same positions. Training on 3 mm input noise costs the
linear model more than its whole lead over constant velocity — why ``predictor.train.input_noise``
defaults to 1 mm.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402


def mm(pred: torch.Tensor, target: torch.Tensor) -> float:
    return float((pred - target).norm(dim=-1).mean()) * 1000.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lags", type=int, default=8)
    ap.add_argument("--sigmas", default="0,0.001,0.003,0.01", help="training input noise σ values, metres")
    args, overrides = ap.parse_known_args()
    torch.set_num_threads(1)
    from data_pipeline import human_motion_artifact
    from predictor.data import load_motion
    from predictor.evaluate import fit_linear_ar
    from trackrl_core.stage import compose

    data = load_motion(human_motion_artifact(compose("predictor_train", overrides)))

    def split(s: int) -> list[torch.Tensor]:
        return [data.fingertips[int(data.seq_start[i]):int(data.seq_start[i + 1])].double()
                for i in data.sequences(s).tolist()]

    train, val = split(0), split(1)
    gen = torch.Generator().manual_seed(0)
    # scored like the table's linear_ar row, but only from step `lags` on (no standing-still padding)
    past = [torch.stack([x[args.lags - k:len(x) - k] for k in range(1, args.lags + 1)], 1) for x in val
            if len(x) > args.lags]                                         # [T', lags, 5, 3]
    hist, target = torch.cat(past), torch.cat([x[args.lags:] for x in val if len(x) > args.lags])
    print(f"{len(train)} train / {len(val)} val sequences, {len(target)} scored validation steps, {args.lags} lags")
    print(f"constant position   {mm(hist[:, 0], target):6.2f} mm")
    print(f"constant velocity   {mm(2 * hist[:, 0] - hist[:, 1], target):6.2f} mm")
    for sigma in (float(s) for s in args.sigmas.split(",")):
        w = fit_linear_ar(train, args.lags, sigma, 1 if sigma == 0 else 5, gen).double()
        pred = hist[:, 0] + ((hist[:, 1:] - hist[:, :1]) * w[None, :, None, None]).sum(1)
        print(f"linear AR, train σ={sigma * 1000:4.1f} mm: {mm(pred, target):6.2f} mm   weights {w.numpy().round(3)}")


if __name__ == "__main__":
    main()
