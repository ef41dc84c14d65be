"""Validation metrics of Π_h, in millimetres per fingertip, against two baselines on the same steps.

* one-step error: ‖k̂_{t+1} − k_{t+1}‖ for every validation step t ≥ 1 that has a target, next to
  constant position (k̂ = k_t), constant velocity (k̂ = 2k_t − k_{t−1}) and a linear autoregressive
  predictor fitted on the training split (:func:`fit_linear_ar`: k̂ = k_t + Σ_j w_j (k_{t−j} − k_t),
  j = 1..7, seven weights shared by all fingertips and axes) — what a 7-number model gets, so a
  transformer that loses to it is undertrained, overfit or trained on too much input noise;
* closed-loop drift: from starts t0 (every ``stride`` steps) the model is fed the true stream up
  to t0 and then its own predictions; the error at step H (5, 10, 20) after t0, next to the
  baselines extrapolated from t0. Rollouts run through :class:`IncrementalPredictor`, the decoder
  the RL loop uses.
"""

from __future__ import annotations

import numpy as np
import torch

from trackrl_core import atomic
from predictor.data import MotionData, clouds_at, gather, tile_windows
from predictor.incremental import IncrementalPredictor
from predictor.model import Predictor

FINGERS = ("thumb", "index", "middle", "ring", "little")
METHODS = ("model", "constant_position", "constant_velocity")   # one-step and drift
LINEAR = "linear_ar"                                              # one-step only
LINEAR_LAGS = 8


def fit_linear_ar(seqs: list[torch.Tensor], lags: int = LINEAR_LAGS, sigma: float = 0.0, copies: int = 1,
                  gen: torch.Generator | None = None) -> torch.Tensor | None:
    """Least-squares weights [lags-1] of k̂_{t+1} = k_t + Σ_j w_j (k_{t−j} − k_t) over sequences
    [T, 5, 3] (inputs optionally noised with σ, ``copies`` noisy passes); None if none is long enough."""
    feats, targets = [], []
    for _ in range(copies):
        for x in seqs:
            x = x.double()
            if len(x) <= lags:
                continue
            xn = x + sigma * torch.randn(x.shape, generator=gen, dtype=x.dtype, device=x.device) if sigma > 0 else x
            past = torch.stack([xn[lags - k:len(x) - k] for k in range(1, lags + 1)], dim=-1)  # [T', 5, 3, lags]
            feats.append((past[..., 1:] - past[..., :1]).reshape(-1, lags - 1))
            targets.append((x[lags:] - past[..., 0]).reshape(-1, 1))
    if not feats:
        return None
    a, b = torch.cat(feats).cpu(), torch.cat(targets).cpu()
    return torch.linalg.lstsq(a, b, driver="gelsd").solution.view(-1).float()


def linear_ar_predict(kp: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Next keypoints for every position of windows kp [B, W, 5, 3]; before a window's first step the
    stream is taken as standing still (its first frame repeated)."""
    lags = w.numel() + 1
    pos = torch.arange(kp.shape[1], device=kp.device)
    idx = (pos[:, None] - torch.arange(1, lags, device=kp.device)[None]).clamp_min(0)   # [W, lags-1]
    past = kp[:, idx]                                                                  # [B, W, lags-1, 5, 3]
    return kp + ((past - kp[:, :, None]) * w.to(kp)[None, None, :, None, None]).sum(2)


@torch.no_grad()
def one_step_errors(model: Predictor, data: MotionData, seqs: torch.Tensor, window: int,
                    batch_size: int = 256, linear_w: torch.Tensor | None = None) -> dict:
    r = model.cfg.receptive_field
    windows = tile_windows(data, seqs, window, r)
    dev = data.fingertips.device
    names = METHODS + ((LINEAR,) if linear_w is not None else ())
    sums = {k: torch.zeros(5, device=dev) for k in names}
    count = 0
    for i in range(0, windows.shape[0], batch_size):
        b = gather(data, windows[i:i + batch_size].to(dev), window, r)
        pred = model(b.kp, b.clouds, b.obj_mask, b.label, timestep=b.timestep)
        m = b.score & b.has_prev
        preds = (pred, b.kp, 2 * b.kp - b.prev) + ((linear_ar_predict(b.kp, linear_w),) if linear_w is not None else ())
        for k, p in zip(names, preds):
            sums[k] += (p - b.target).norm(dim=-1)[m].sum(0)
        count += int(m.sum())
    return {k: (v / max(count, 1) * 1000).tolist() for k, v in sums.items()} | {"steps": count}


@torch.no_grad()
def drift_errors(model: Predictor, data: MotionData, seqs: torch.Tensor, horizons, stride: int = 2,
                 max_envs: int = 4096) -> dict:
    """Closed-loop error curves [Hmax] per method (mean over fingertips) and per-fingertip errors at
    each horizon; horizons longer than every validation sequence allows are left out."""
    hmax = max(horizons)
    pairs = [(s, t0) for s in seqs.tolist() for t0 in range(1, int(data.lengths[s]) - hmax, stride)]
    if not pairs:
        return {"rollouts": 0, "horizons": {}, "curves": {}}
    dev = data.fingertips.device
    errs = {k: [] for k in METHODS}
    for c in range(0, len(pairs), max_envs):
        chunk = torch.tensor(pairs[c:c + max_envs], device=dev)
        seq, t0 = chunk[:, 0], chunk[:, 1]
        base, n, rows = data.seq_start[seq], data.lengths[seq], data.seq_rows[seq]
        fp = data.fingertips
        inc = IncrementalPredictor(model, len(chunk), dev)
        err = torch.zeros(len(chunk), hmax, 5, device=dev)
        prev_pred = torch.zeros(len(chunk), 5, 3, device=dev)
        for j in range(int(t0.max()) + hmax):
            frame = base + torch.clamp(torch.full_like(n, j), max=n - 1)
            feed = torch.where((j <= t0)[:, None, None], fp[frame], prev_pred)
            pred = inc.step(feed, clouds_at(data, frame[:, None], rows)[:, 0], rows >= 0, data.seq_goal[seq])
            h = j + 1 - t0
            ok = (h >= 1) & (h <= hmax)
            truth = fp[base + torch.clamp(torch.full_like(n, j + 1), max=n - 1)]
            err[ok, (h[ok] - 1)] = (pred - truth).norm(dim=-1)[ok]
            prev_pred = pred
        k0, km1 = fp[base + t0], fp[base + t0 - 1]
        steps = torch.arange(1, hmax + 1, device=dev)
        truth = fp[(base + t0)[:, None] + steps[None]]                           # [N, H, 5, 3]
        cp = (k0[:, None] - truth).norm(dim=-1)
        cv = (k0[:, None] + steps[None, :, None, None] * (k0 - km1)[:, None] - truth).norm(dim=-1)
        for k, e in zip(METHODS, (err, cp, cv)):
            errs[k].append(e)
    errs = {k: torch.cat(v) * 1000 for k, v in errs.items()}                    # [R, H, 5] mm
    return {"rollouts": len(pairs),
            "horizons": {str(h): {k: e[:, h - 1].mean(0).tolist() for k, e in errs.items()} for h in horizons},
            "curves": {k: e.mean(dim=(0, 2)).tolist() for k, e in errs.items()}}


def evaluate(model: Predictor, data: MotionData, ecfg: dict, window: int) -> dict:
    from predictor.guidance import guidance_eval
    from predictor.guidance_far import far_guidance_eval

    val = data.sequences(1)
    if val.numel() == 0:
        return {"split": "val", "sequences": 0}
    train = [data.fingertips[int(data.seq_start[s]):int(data.seq_start[s + 1])] for s in data.sequences(0).tolist()]
    linear_w = fit_linear_ar(train)
    guide = ecfg.get("guidance")
    return {"split": "val", "sequences": int(val.numel()),
            "one_step_mm": one_step_errors(model, data, val, window, int(ecfg["batch_size"]), linear_w),
            "linear_ar_weights": None if linear_w is None else linear_w.tolist(),
            "drift_mm": drift_errors(model, data, val, list(ecfg["horizons"]), int(ecfg["stride"])),
            **({"guidance": guidance_eval(model, data, val, guide)} if guide else {}),
            **({"guidance_far": far_guidance_eval(model, data, val, ecfg["guidance_far"])}
               if ecfg.get("guidance_far") else {})}


def format_table(metrics: dict) -> str:
    if not metrics.get("sequences"):
        return "no validation sequences: nothing evaluated"
    one = metrics["one_step_mm"]
    lines = [f"one-step error on {metrics['sequences']} validation sequences ({one['steps']} steps), mm",
             f"{'':20s}" + "".join(f"{f:>8s}" for f in FINGERS) + f"{'mean':>8s}"]
    for k in METHODS + (LINEAR,):
        if k in one:
            lines.append(f"{k:20s}" + "".join(f"{v:8.2f}" for v in one[k]) + f"{np.mean(one[k]):8.2f}")
    d = metrics["drift_mm"]
    if d["horizons"]:
        hs = list(d["horizons"])
        lines.append(f"closed-loop drift ({d['rollouts']} rollouts): mean error at step H, mm")
        lines.append(f"{'':20s}" + "".join(f"{'H=' + h:>8s}" for h in hs))
        for k in METHODS:
            lines.append(f"{k:20s}" + "".join(f"{np.mean(d['horizons'][h][k]):8.2f}" for h in hs))
    else:
        lines.append("closed-loop drift: no validation sequence is long enough")
    if metrics.get("guidance"):
        from predictor.guidance import format_guidance

        lines.append(format_guidance(metrics["guidance"]))
    if metrics.get("guidance_far"):
        from predictor.guidance_far import format_far_guidance

        lines.append(format_far_guidance(metrics["guidance_far"]))
    return "\n".join(lines)


def plot(metrics: dict, path, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    if metrics.get("sequences"):
        one = metrics["one_step_mm"]
        x = np.arange(6)
        shown = [k for k in METHODS + (LINEAR,) if k in one]
        width = 0.8 / len(shown)
        for i, k in enumerate(shown):
            a.bar(x + (i - (len(shown) - 1) / 2) * width, list(one[k]) + [np.mean(one[k])], width, label=k)
        a.set_xticks(x, list(FINGERS) + ["mean"])
        a.set_ylabel("one-step error (mm)")
        a.legend()
        for k, curve in metrics["drift_mm"]["curves"].items():
            b.plot(np.arange(1, len(curve) + 1), curve, label=k)
        b.set_xlabel("closed-loop step H")
        b.set_ylabel("mean fingertip error (mm)")
        b.legend()
    fig.suptitle(title or "Π_h on the validation split")
    fig.tight_layout()
    atomic.save_figure(fig, path, dpi=100)
    plt.close(fig)


@torch.no_grad()
def viz_sequences(model: Predictor, data: MotionData, count: int):
    """[(true [n,5,3], predicted one-step [n,5,3] aligned to the same frames, clouds [n,K,P,3],
    mask [K])] for the first ``count`` validation sequences (prediction of frame t made at t-1)."""
    out = []
    for s in data.sequences(1)[:count].tolist():
        n = int(data.lengths[s])
        if n < 2:
            continue
        w = torch.tensor([[s, 0]], device=data.fingertips.device)
        b = gather(data, w, n - 1, model.cfg.receptive_field)
        pred = model(b.kp, b.clouds, b.obj_mask, b.label, timestep=b.timestep)[0]
        true = data.fingertips[int(data.seq_start[s]):int(data.seq_start[s + 1])]
        pred = torch.cat([true[:1], pred])  # frame 0 has no prediction: show the truth
        clouds = clouds_at(data, torch.arange(int(data.seq_start[s]), int(data.seq_start[s + 1]),
                                              device=true.device)[None], data.seq_rows[s:s + 1])[0]
        out.append((true.cpu().numpy(), pred.cpu().numpy(), clouds.cpu().numpy(),
                    (data.seq_rows[s] >= 0).cpu().numpy()))
    return out
