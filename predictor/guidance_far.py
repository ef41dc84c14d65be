"""Guidance from off-distribution starts: does Π_h lead a hand to the object from *wherever* it is?

The RL policy starts far from any human clip (the robot's home, 15-20 cm from the object, a hand
shape no human has) and may stop or move away: if Π_h then predicts stillness, tracking it pays for
holding still far from the object — the degenerate optimum of r_track. This benchmark starts
closed-loop rollouts (Π_h's predictions fed back as the next fingertips; the scene's object clouds
and goal label fixed) from histories of ``context`` steps whose closest fingertip ends ``d`` metres
from the goal object's surface (the hand on a random ray from the object's centre, above the table),
for each ``d`` in ``distances_m`` and each kind of history:

``still``   the human's hand shape of the scene's first frame, not moving;
``away``    the same shape moving straight away from the object at ``away_speed`` m/s;
``robot``   the robot's fingertip map in its home pose (``robot_shape``: offsets from the centroid,
            thumb..little, of ``conf/robot/<robot>.yaml``'s keypoint map; tests/test_guidance_far.py
            checks them against the env), not moving.

Scenes are the validation split's sequences at their first frame (cycled for ``rollouts`` per cell).
Scores per (kind, distance), over ``steps`` closed-loop steps:

``reach``    fraction of rollouts whose closest fingertip comes within ``reach_mm`` of the goal
             object's surface (its cloud) at any step;
``end_mm``   the closest fingertip's distance to that surface after the last step (mean);
``cos``      the cosine between the first predicted step of the fingertip centroid and the direction
             from the centroid to the object's centre (mean; 1 = straight at it).

``ablations`` repeats ``still`` with the object clouds hidden (``no_objects``: every object slot
masked) and with the goal label 0 (``no_label``): a Π_h that uses the scene must do worse without it.
"""

from __future__ import annotations

import torch

from predictor.data import MotionData, clouds_at
from predictor.incremental import IncrementalPredictor
from predictor.model import Predictor

KINDS = ("still", "away", "robot")
ABLATIONS = ("no_objects", "no_label")
MIN_HEIGHT = 0.02   # every fingertip of a start at least this above the table (m)


def start_directions(centre: torch.Tensor, shape: torch.Tensor, d: float, gen: torch.Generator) -> torch.Tensor:
    """Unit vectors [N, 3] (rejection-sampled, upper half-sphere) such that ``centre + d*u + shape``
    keeps every fingertip ``MIN_HEIGHT`` above the table; straight up where none is found."""
    n = centre.shape[0]
    out = torch.zeros(n, 3)
    out[:, 2] = 1.0
    todo = torch.ones(n, dtype=torch.bool)
    low = shape[..., 2].min(dim=-1).values                         # [N] lowest fingertip offset
    for _ in range(64):
        if not bool(todo.any()):
            break
        u = torch.randn(n, 3, generator=gen)
        u[:, 2] = u[:, 2].abs()
        u = u / u.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        ok = todo & (centre[:, 2] + d * u[:, 2] + low >= MIN_HEIGHT)
        out[ok] = u[ok]
        todo &= ~ok
    return out


def scenes(data: MotionData, seqs: torch.Tensor, n: int):
    """For ``n`` rollouts cycling over ``seqs``: first-frame clouds [n, K, P, 3], object mask [n, K],
    goal label [n], the goal object's cloud [n, P, 3] and the human's first-frame fingertips [n, 5, 3]."""
    pick = seqs[torch.arange(n) % len(seqs)]
    frames = data.seq_start[pick]
    rows = data.seq_rows[pick]
    clouds = clouds_at(data, frames[:, None], rows)[:, 0]
    goal = clouds[torch.arange(n), data.seq_target[pick]]
    return clouds, rows >= 0, data.seq_goal[pick], goal, data.fingertips[frames]


def surface_distance(kp: torch.Tensor, cloud: torch.Tensor) -> torch.Tensor:
    """[N] the closest of fingertips kp [N, 5, 3] to the nearest point of cloud [N, P, 3]."""
    return torch.cdist(kp, cloud).min(dim=-1).values.min(dim=-1).values


def place(centre, u, shape, goal, d: float) -> torch.Tensor:
    """[N] t such that the hand ``centre + t*u + shape`` has its closest fingertip ``d`` from the
    goal's surface (bisection along the ray; the distance grows with t once the hand is clear)."""
    lo, hi = torch.zeros(len(u)), torch.full((len(u),), d + 1.0)
    for _ in range(40):
        mid = (lo + hi) / 2
        near = surface_distance((centre + mid[:, None] * u)[:, None] + shape, goal) < d
        lo, hi = torch.where(near, mid, lo), torch.where(near, hi, mid)
    return (lo + hi) / 2


def histories(kind: str, hand: torch.Tensor, goal: torch.Tensor, d: float, context: int, cfg: dict,
              gen: torch.Generator) -> torch.Tensor:
    """[N, context, 5, 3]: a history of ``kind`` whose last step has its closest fingertip ``d`` from
    the goal object's surface (the hand on a ray from the object's centre)."""
    centre = goal.mean(dim=1)                                      # [N, 3] the object's centre
    if kind == "robot":
        shape = torch.as_tensor(cfg["robot_shape"], dtype=hand.dtype)[None].expand(len(hand), 5, 3)
    else:
        shape = hand - hand.mean(dim=1, keepdim=True)
    radius = (goal - centre[:, None]).norm(dim=-1).max(dim=1).values
    u = start_directions(centre, shape, d + float(radius.max()), gen)
    end = centre + place(centre, u, shape, goal, d)[:, None] * u   # [N, 3] centroid at the last step
    steps = torch.arange(context - 1, -1, -1, dtype=hand.dtype)    # steps before the last one
    speed = float(cfg["away_speed"]) / float(cfg["fps"]) if kind == "away" else 0.0
    path = end[:, None] - speed * steps[None, :, None] * u[:, None]   # moving along +u, away from the object
    return path[:, :, None] + shape[:, None]


@torch.no_grad()
def rollout(model: Predictor, hist: torch.Tensor, clouds, mask, label, goal, steps: int):
    """Feed ``hist`` [N, L, 5, 3] then ``steps`` of Π_h's own predictions: (per-step closest fingertip
    to the goal surface [N, steps] m, first predicted step [N, 5, 3])."""
    dev = next(model.parameters()).device
    n = hist.shape[0]
    inc = IncrementalPredictor(model, n, dev)
    clouds, mask, label, goal = clouds.to(dev), mask.to(dev), label.to(dev), goal.to(dev)
    kp = hist[:, 0].to(dev)
    for j in range(hist.shape[1]):
        kp = inc.step(hist[:, j].to(dev), clouds, mask, label)    # the last one: the first prediction
    first = kp - hist[:, -1].to(dev)
    dist = torch.zeros(n, steps, device=dev)
    for j in range(steps):
        dist[:, j] = surface_distance(kp, goal)
        if j + 1 < steps:
            kp = inc.step(kp, clouds, mask, label)
    return dist.cpu(), first.cpu()


def cell(model, hist, clouds, mask, label, goal, cfg) -> dict:
    dist, first = rollout(model, hist, clouds, mask, label, goal, int(cfg["steps"]))
    to_obj = goal.mean(dim=1) - hist[:, -1].mean(dim=1)
    step = first.mean(dim=1)
    cos = (step * to_obj).sum(-1) / (step.norm(dim=-1) * to_obj.norm(dim=-1)).clamp_min(1e-12)
    return {"reach": float((dist.min(dim=1).values < float(cfg["reach_mm"]) / 1000).float().mean()),
            "end_mm": float(dist[:, -1].mean() * 1000), "cos": float(cos.mean()),
            "step_mm": float(step.norm(dim=-1).mean() * 1000), "n": int(len(hist))}


def far_guidance_eval(model: Predictor, data: MotionData, seqs: torch.Tensor, cfg: dict) -> dict:
    """The table of the module docstring (``cfg``: ``predictor.eval.guidance_far``)."""
    data = data.to("cpu")
    if len(seqs) == 0:
        return {}
    n = int(cfg["rollouts"])
    gen = torch.Generator().manual_seed(int(cfg["seed"]))
    clouds, mask, label, goal, hand = scenes(data, seqs.cpu(), n)
    context = model.cfg.context
    c = {**cfg, "fps": model.cfg.fps}
    table: dict = {}
    for d in cfg["distances_m"]:
        for kind in KINDS:
            hist = histories(kind, hand, goal, float(d), context, c, gen)
            table.setdefault(kind, {})[f"{float(d):g}"] = cell(model, hist, clouds, mask, label, goal, c)
        if cfg.get("ablations", True):
            hist = histories("still", hand, goal, float(d), context, c, gen)
            table.setdefault("no_objects", {})[f"{float(d):g}"] = cell(
                model, hist, clouds, torch.zeros_like(mask), label, goal, c)
            table.setdefault("no_label", {})[f"{float(d):g}"] = cell(
                model, hist, clouds, mask, torch.zeros_like(label), goal, c)
    return {"rollouts": n, "scenes": int(len(seqs)), "steps": int(cfg["steps"]), "reach_mm": float(cfg["reach_mm"]),
            "table": table}


def format_far_guidance(g: dict) -> str:
    if not g.get("table"):
        return "guidance from far starts: no validation scene"
    lines = [f"guidance from far starts: {g['rollouts']} closed-loop rollouts of {g['steps']} steps per cell over "
             f"{g['scenes']} validation scenes; reach = closest fingertip within {g['reach_mm']:g} mm of the goal's "
             f"surface", f"{'history':11s} {'start m':>7s} {'reach':>6s} {'end mm':>7s} {'cos':>6s} {'step mm':>8s}"]
    for kind, by_d in g["table"].items():
        for d, s in by_d.items():
            lines.append(f"{kind:11s} {d:>7s} {s['reach']:6.2f} {s['end_mm']:7.1f} {s['cos']:6.2f} {s['step_mm']:8.2f}")
    return "\n".join(lines)


def far_guidance_gate(g: dict, near: float = 0.8, far: float = 0.5, far_from: float = 0.5) -> list[str]:
    """The goal's misses: kinds x distances below ``near`` reach (``far`` from ``far_from`` m on)."""
    misses = []
    for kind in KINDS:
        for d, s in (g.get("table") or {}).get(kind, {}).items():
            want = far if float(d) >= far_from else near
            if s["reach"] < want:
                misses.append(f"{kind}@{d}m reach {s['reach']:.2f} < {want:.2f}")
    return misses
