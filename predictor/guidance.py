"""Guidance evaluation of Π_h: does it lead a hand that is *not* on a human trajectory to the object?

In the RL loop Π_h reads the robot's own fingertip history — centimetres off any human trajectory
and on its own timing — and its predictions are the targets the policy is rewarded for tracking
(paper, Method, Eq. 2). One-step error on clean human inputs does not measure that: a model close to
constant velocity scores well there and then r_track only penalises acceleration. This module
measures guidance on the validation split:

Grasp frame t_g of a sequence: the first frame at which its goal object (``seq_target``) is more
than ``lift_mm`` above its first-frame height (sequences whose object never lifts are skipped).

Robot-like histories (perturbations of the human's fingertips up to the rollout start t0):
``none``; ``offset_<d>mm``: every fingertip shifted by d along a random unit vector (z >= 0, one
per rollout); ``lag_<f>``: the hand moving at f x the human's speed (frame j shows the human at
j*f, interpolated) — a robot that lags the human's timing.

Closed loop: from t0 = t_g - H (H in ``horizons``; rollouts with t0 < 1 are skipped) Π_h is fed its
own predictions up to t_g + ``lift_steps``; the objects move as recorded (static until the human
grasps). Next to the model (its cached decoder, as in the RL loop; ``window`` adds the released
code's sliding window of L steps, recomputed), constant velocity and constant position from the
same perturbed history. Scores at t_g, mean over rollouts:

``surf_mm``  mean fingertip distance to the nearest point of the goal object's cloud (the human's
             own value is the ``human`` row of the table);
``err_mm``   mean fingertip distance to the human's fingertips (the object is where it was for the
             human, so this is also the object-relative error);
``reach``    fraction of rollouts with ``surf_mm`` < ``reach_mm``;
``rise``     among rollouts whose object rises >= ``rise_mm`` in the ``lift_steps`` after t_g, the
             fraction whose predicted fingertips (mean z) rise at least half as much.

Past the training horizon (RL episodes are 600 steps, human clips ~50): ``static`` feeds each
validation clip and then its last frame held still for ``hold_steps`` and reports the predicted
one-step displacement ‖k̂_{t+1} − k_t‖ (mm; ideal 0) in bins of steps past the clip's end.
"""

from __future__ import annotations

import numpy as np
import torch

from trackrl_core import atomic
from predictor.data import MotionData, clouds_at
from predictor.incremental import IncrementalPredictor
from predictor.model import Predictor

BASELINES = ("constant_velocity", "constant_position")
SCORES = ("surf_mm", "err_mm", "reach", "rise")
STATIC_BINS = ((1, 10), (11, 50), (51, 100), (101, 300))


def grasp_frames(data: MotionData, seqs: torch.Tensor, lift_mm: float = 10.0) -> torch.Tensor:
    """Per sequence the first frame (index within the sequence) its goal object is ``lift_mm`` above
    its first-frame height; -1 if it never is."""
    out = []
    for s in seqs.tolist():
        a, b = int(data.seq_start[s]), int(data.seq_start[s + 1])
        z = data.object_pos[a:b, int(data.seq_target[s]), 2]
        up = torch.nonzero(z - z[0] > lift_mm / 1000.0).flatten()
        out.append(int(up[0]) if len(up) else -1)
    return torch.tensor(out, dtype=torch.long, device=data.fingertips.device)


def surface_distance(kp: torch.Tensor, cloud: torch.Tensor) -> torch.Tensor:
    """[N, 5] distance of each fingertip kp [N, 5, 3] to the nearest point of cloud [N, P, 3]."""
    return torch.cdist(kp, cloud).min(dim=-1).values


def score(traj: torch.Tensor, human: torch.Tensor, cloud_g: torch.Tensor, t_g: torch.Tensor,
          obj_rise: torch.Tensor, lift_steps: int, reach_mm: float, rise_mm: float) -> dict:
    """Scores of trajectories traj [N, J, 5, 3] against the human's human [N, J, 5, 3]; cloud_g [N, P, 3]
    the goal object's cloud at t_g [N]; obj_rise [N] its rise (m) from t_g to t_g + lift_steps."""
    idx = torch.arange(len(traj), device=traj.device)
    at_g = traj[idx, t_g]
    surf = surface_distance(at_g, cloud_g).mean(-1)
    err = (at_g - human[idx, t_g]).norm(dim=-1).mean(-1)
    lifted = obj_rise >= rise_mm / 1000.0
    k_rise = traj[idx, t_g + lift_steps, :, 2].mean(-1) - at_g[..., 2].mean(-1)
    rose = (k_rise >= 0.5 * obj_rise)[lifted].float()
    return {"surf_mm": float(surf.mean() * 1000), "err_mm": float(err.mean() * 1000),
            "reach": float((surf < reach_mm / 1000.0).float().mean()),
            "rise": float(rose.mean()) if rose.numel() else float("nan"), "n": int(len(traj)),
            "n_lifted": int(rose.numel())}


def perturb(human: torch.Tensor, kind: str, value: float, gen: torch.Generator) -> torch.Tensor:
    """A robot-like history from the human's fingertips human [N, J, 5, 3] (see module docstring)."""
    if kind == "none":
        return human.clone()
    if kind == "offset":
        u = torch.randn(len(human), 3, generator=gen).to(human)
        u[:, 2] = u[:, 2].abs()
        u = u / u.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        return human + value * u[:, None, None]
    if kind == "lag":
        t = torch.arange(human.shape[1], device=human.device, dtype=human.dtype) * value
        lo = t.floor().long().clamp(max=human.shape[1] - 1)
        hi = (lo + 1).clamp(max=human.shape[1] - 1)
        w = (t - lo)[None, :, None, None]
        return human[:, lo] * (1 - w) + human[:, hi] * w
    raise ValueError(f"unknown perturbation {kind!r}")


@torch.no_grad()
def closed_loop(model: Predictor, data: MotionData, seq: torch.Tensor, frames: torch.Tensor,
                history: torch.Tensor, t0: torch.Tensor, window: int | None = None) -> torch.Tensor:
    """Trajectories [N, J, 5, 3]: ``history`` up to t0 [N], then Π_h's own predictions; clouds of
    sequence ``seq`` [N] at ``frames`` [N, J] (global frame indices)."""
    n, j_max = frames.shape
    dev = data.fingertips.device
    inc = IncrementalPredictor(model, n, dev) if window is None else \
        IncrementalPredictor(model, n, dev, mode="recompute", history=int(window))
    rows, label = data.seq_rows[seq], data.seq_goal[seq]
    traj = history.clone()
    for j in range(j_max - 1):
        pred = inc.step(traj[:, j], clouds_at(data, frames[:, j:j + 1], rows)[:, 0], rows >= 0, label)
        follow = j + 1 > t0                                      # steps after t0 are the model's own
        traj[follow, j + 1] = pred[follow]
    return traj


def extrapolate(history: torch.Tensor, t0: torch.Tensor, velocity: bool) -> torch.Tensor:
    """Constant velocity / constant position from the history's last two steps at t0 [N]."""
    idx = torch.arange(len(history), device=history.device)
    k0, km1 = history[idx, t0], history[idx, t0 - 1]
    steps = (torch.arange(history.shape[1], device=history.device)[None] - t0[:, None]).clamp(min=0)
    out = k0[:, None] + (steps[..., None, None] * (k0 - km1)[:, None] if velocity else 0.0)
    keep = steps == 0
    return torch.where(keep[..., None, None], history, out)


def guidance_eval(model: Predictor, data: MotionData, seqs: torch.Tensor, cfg: dict) -> dict:
    """The table of the module docstring for sequences ``seqs`` (the validation split)."""
    c = cfg   # predictor.eval.guidance (conf/predictor/paper.yaml documents every key)
    dev = data.fingertips.device
    t_g_all = grasp_frames(data, seqs, float(c["lift_mm"]))
    lift = int(c["lift_steps"])
    gen = torch.Generator().manual_seed(int(c["seed"]))
    perturbations = [("none", "none", 0.0)] + [(f"offset_{int(d)}mm", "offset", d / 1000.0) for d in c["offsets_mm"]] \
        + [(f"lag_{f:g}", "lag", float(f)) for f in c["lags"]]
    methods = ["model"] + (["model_window"] if c["window"] else []) + list(BASELINES)
    table: dict = {}
    human_surf = []
    for h in c["horizons"]:
        keep = (t_g_all - int(h) >= 1)
        sel, t_g = seqs[keep], t_g_all[keep]
        if len(sel) == 0:
            continue
        n_len = data.lengths[sel]
        j = torch.arange(int((t_g + lift).max()) + 1, device=dev)
        frames = data.seq_start[sel][:, None] + torch.minimum(j[None], n_len[:, None] - 1)
        human = data.fingertips[frames]                                        # [N, J, 5, 3]
        t_gc = t_g.clamp(max=j.numel() - 1)
        cloud_g = clouds_at(data, frames[torch.arange(len(sel)), t_gc][:, None], data.seq_rows[sel])[:, 0]
        cloud_g = cloud_g[torch.arange(len(sel)), data.seq_target[sel]]        # [N, P, 3]
        tgt = data.seq_target[sel]
        obj_z = data.object_pos[frames][torch.arange(len(sel))[:, None], j[None], tgt[:, None], 2]   # [N, J]
        idx = torch.arange(len(sel), device=dev)
        obj_rise = obj_z[idx, (t_g + lift).clamp(max=j.numel() - 1)] - obj_z[idx, t_g]
        human_surf.append(surface_distance(human[idx, t_g], cloud_g).mean(-1))
        t0 = t_g - int(h)
        for name, kind, value in perturbations:
            hist = perturb(human, kind, value, gen)
            trajs = {"model": closed_loop(model, data, sel, frames, hist, t0)}
            if c["window"]:
                trajs["model_window"] = closed_loop(model, data, sel, frames, hist, t0, window=model.cfg.context)
            trajs["constant_velocity"] = extrapolate(hist, t0, velocity=True)
            trajs["constant_position"] = extrapolate(hist, t0, velocity=False)
            table.setdefault(name, {})[str(h)] = {
                m: score(trajs[m], human, cloud_g, t_g, obj_rise, lift, c["reach_mm"], c["rise_mm"]) for m in methods}
    hs = torch.cat(human_surf) if human_surf else torch.zeros(0)
    return {"sequences": int(len(seqs)), "grasped": int((t_g_all >= 0).sum()), "methods": methods,
            "human_surf_mm": float(hs.mean() * 1000) if hs.numel() else float("nan"),
            "table": table, "static": static_drift(model, data, seqs, int(c["hold_steps"]), bool(c["window"]))}


@torch.no_grad()
def static_drift(model: Predictor, data: MotionData, seqs: torch.Tensor, hold_steps: int, window: bool) -> dict:
    """Predicted one-step displacement (mm) while the history is the clip then its last frame held."""
    if len(seqs) == 0 or hold_steps < 1:
        return {}
    dev = data.fingertips.device
    n_len = data.lengths[seqs]
    j = torch.arange(int(n_len.max()) + hold_steps, device=dev)
    frames = data.seq_start[seqs][:, None] + torch.minimum(j[None], n_len[:, None] - 1)
    hist = data.fingertips[frames]
    out = {}
    for name, win in (("model", None),) + ((("model_window", model.cfg.context),) if window else ()):
        inc = IncrementalPredictor(model, len(seqs), dev) if win is None else \
            IncrementalPredictor(model, len(seqs), dev, mode="recompute", history=int(win))
        rows, label = data.seq_rows[seqs], data.seq_goal[seqs]
        disp = torch.zeros(len(seqs), len(j), device=dev)
        for k in range(len(j)):
            pred = inc.step(hist[:, k], clouds_at(data, frames[:, k:k + 1], rows)[:, 0], rows >= 0, label)
            disp[:, k] = (pred - hist[:, k]).norm(dim=-1).mean(-1)
        past = j[None] - (n_len[:, None] - 1)                                   # steps past the clip's end
        out[name] = {f"{a}-{b}": float(disp[(past >= a) & (past <= b)].mean() * 1000) for a, b in STATIC_BINS
                     if bool(((past >= a) & (past <= b)).any())}
    return out


def format_guidance(g: dict) -> str:
    if not g.get("table"):
        return f"guidance: no validation sequence with a lift and enough history ({g.get('grasped', 0)} grasped)"
    lines = [f"guidance on {g['sequences']} validation sequences ({g['grasped']} with a lift); at the human's "
             f"grasp frame; human's own fingertip-to-surface distance {g['human_surf_mm']:.1f} mm",
             f"{'history':14s} {'H':>3s} {'method':20s} {'surf mm':>8s} {'err mm':>8s} {'reach':>6s} {'rise':>6s} {'n':>4s}"]
    for pert, by_h in g["table"].items():
        for h, by_m in by_h.items():
            for m, s in by_m.items():
                lines.append(f"{pert:14s} {h:>3s} {m:20s} {s['surf_mm']:8.1f} {s['err_mm']:8.1f} {s['reach']:6.2f} "
                             f"{s['rise']:6.2f} {s['n']:4d}")
    for m, bins in (g.get("static") or {}).items():
        lines.append(f"static hold, {m}: predicted step (mm) by steps past the clip's end: "
                     + ", ".join(f"{k}: {v:.2f}" for k, v in bins.items()))
    return "\n".join(lines)


def plot_guidance(g: dict, path, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    perts = list(g.get("table", {}))
    fig, axes = plt.subplots(1, max(1, len(perts)), figsize=(3.6 * max(1, len(perts)), 3.4), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, pert in zip(axes, perts):
        hs = list(g["table"][pert])
        for m in g["methods"]:
            ax.plot([int(h) for h in hs], [g["table"][pert][h][m]["surf_mm"] for h in hs], "o-", label=m)
        ax.axhline(g["human_surf_mm"], color="k", ls=":", label="human")
        ax.set_title(pert)
        ax.set_xlabel("closed-loop steps H before the grasp")
    axes[0].set_ylabel("fingertip-to-object distance at grasp (mm)")
    axes[-1].legend(fontsize=7)
    fig.suptitle(title or "Π_h guidance: robot-like histories, closed loop")
    fig.tight_layout()
    atomic.save_figure(fig, path, dpi=100)
    plt.close(fig)
