"""A linear autoregressive next-fingertip predictor (not a test): what one-step error the data allow,
and what training-time input noise costs on clean validation inputs.

    python benchmarks/predictor_linear_baseline.py                   # stage-1 defaults (synthetic)
    python benchmarks/predictor_linear_baseline.py --lags 8 --sigmas 0,0.001,0.003,0.01 source=dexycb

The model: x̂_t = x_{t-1} + Σ_k w_k (x_{t-k} - x_{t-1}), k = 2..lags, one weight per lag shared by all
fingertips and axes (translation invariant, 7 numbers for 8 lags), least squares on the training
split with Gaussian noise σ added to its inputs (5 noisy copies), scored on the clean validation
split like ``trackrl.predictor.evaluate`` (mean Euclidean error over the five fingertips, mm), next to
constant position and constant velocity on the same positions. Extra arguments are Hydra overrides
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


def lag_features(seqs: list[torch.Tensor], lags: int, sigma: float, copies: int, gen: torch.Generator):
    """Inputs (x_{t-k} - x_{t-1}, k = 2..lags) [N, 5, 3, lags-1], base x_{t-1}, targets x_t [N, 5, 3]."""
    feats, bases, targets = [], [], []
    for _ in range(copies):
        for x in seqs:
            if len(x) <= lags:
                continue
            xn = x + sigma * torch.randn(x.shape, generator=gen, dtype=x.dtype) if sigma > 0 else x
            past = torch.stack([xn[lags - k:len(x) - k] for k in range(1, lags + 1)], dim=-1)  # [T', 5, 3, lags]
            feats.append(past[..., 1:] - past[..., :1])
            bases.append(past[..., 0])
            targets.append(x[lags:])
    return torch.cat(feats), torch.cat(bases), torch.cat(targets)


def mm(pred: torch.Tensor, target: torch.Tensor) -> float:
    return float((pred - target).norm(dim=-1).mean()) * 1000.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lags", type=int, default=8)
    ap.add_argument("--sigmas", default="0,0.001,0.003,0.01", help="training input noise σ values, metres")
    args, overrides = ap.parse_known_args()
    torch.set_num_threads(1)
    from data_pipeline import human_motion_artifact
    from trackrl.predictor.data import load_motion
    from trackrl.stage import compose

    data = load_motion(human_motion_artifact(compose("predictor_train", overrides)))

    def split(s: int) -> list[torch.Tensor]:
        return [data.fingertips[int(data.seq_start[i]):int(data.seq_start[i + 1])].double()
                for i in data.sequences(s).tolist()]

    train, val = split(0), split(1)
    gen = torch.Generator().manual_seed(0)
    fv, bv, tv = lag_features(val, args.lags, 0.0, 1, gen)
    print(f"{len(train)} train / {len(val)} val sequences, {len(tv)} scored validation steps, {args.lags} lags")
    print(f"constant position   {mm(bv, tv):6.2f} mm")
    print(f"constant velocity   {mm(bv - fv[..., 0], tv):6.2f} mm")      # x_{t-1} + (x_{t-1} - x_{t-2})
    for sigma in (float(s) for s in args.sigmas.split(",")):
        f, b, t = lag_features(train, args.lags, sigma, 1 if sigma == 0 else 5, gen)
        w = torch.linalg.lstsq(f.reshape(-1, args.lags - 1), (t - b).reshape(-1, 1), driver="gelsd").solution
        pred = bv + (fv @ w).squeeze(-1)
        print(f"linear AR, train σ={sigma * 1000:4.1f} mm: {mm(pred, tv):6.2f} mm   weights {w.view(-1).numpy().round(3)}")


if __name__ == "__main__":
    main()
