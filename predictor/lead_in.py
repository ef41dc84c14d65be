"""Lead-ins: training clips that come to a human clip from far away, after a pause or a retreat,
labelled with corrective targets.

Why: a human clip starts with the hand already on its way (30-50 cm out, moving), so a Π_h trained
on clips alone has never seen a hand that is still, or moving away, or shaped unlike a human hand,
and predicts what such a history does next: stay still, keep going. Tracked by the robot, that is
the degenerate optimum of r_track — hold still far from the object and be paid for it. A lead-in
shows Π_h what should come next from such a state: the way back to the clip.

A lead-in of training clip s joins it at frame j0 (uniform over the frames before its goal object
first rises ``lift_mm``, i.e. while every object is still at rest): its fingertips start with their
centroid ``distance_m`` from the goal object's centre (a random direction above the table), in the
clip's hand shape at j0 plus Gaussian noise per fingertip (its σ uniform in ``shape_noise_m``: up to
hand shapes as unlike a human's as a robot's); they hold still for ``pause_steps``; with
probability ``retreat_fraction`` they first move a further ``retreat_m`` away and pause again; then
every fingertip goes straight to its place at j0 at one speed (the centroid at ``speed_mps``), and
the clip goes on from j0. The objects rest where they are at j0 throughout the lead-in.

Labels (``MotionData.next_fingertips``): on the approach the next frame; on a still or retreating
frame not the next frame but the first step of an approach from there (noise injection with
corrective labels): a frozen history, a retreat or a misshapen hand is always answered by the way
back, never by more of the same. ``copies`` lead-ins are made per training clip (seeded by
``seed``); they are training sequences like any other (the validation split is never extended), so
the DexYCB path gets the same augmentation.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import torch

from predictor.data import MotionData

MIN_HEIGHT = 0.02   # every fingertip of a lead-in at least this above the table (m)


def approach(p0: np.ndarray, p1: np.ndarray, step: float) -> np.ndarray:
    """[n, 5, 3] frames 1..n from fingertips p0 straight to p1 (frame n = p1), the centroid moving
    ``step`` metres per frame (the last frame shorter)."""
    n = max(1, math.ceil(float(np.linalg.norm(p1.mean(0) - p0.mean(0))) / step))
    tau = (np.arange(1, n + 1) / n)[:, None, None]
    return p0 + tau * (p1 - p0)


def first_step(p: np.ndarray, p1: np.ndarray, step: float) -> np.ndarray:
    """The label of a still or retreating frame p: the first frame of ``approach(p, p1, step)``."""
    return approach(p, p1, step)[0]


def hold(p: np.ndarray, n: int) -> np.ndarray:
    return np.repeat(p[None], n, axis=0)


def grasp_frame(data: MotionData, s: int, lift_mm: float) -> int:
    """The first frame (within sequence s) its goal object is ``lift_mm`` above its first height;
    the sequence's last frame if it never is."""
    a, b = int(data.seq_start[s]), int(data.seq_start[s + 1])
    z = data.object_pos[a:b, int(data.seq_target[s]), 2]
    up = torch.nonzero(z - z[0] > lift_mm / 1000.0).flatten()
    return int(up[0]) if len(up) else b - a - 1


def direction(rng: np.random.Generator, centre: np.ndarray, shape: np.ndarray, d: float) -> np.ndarray:
    """A unit vector (upper half-sphere) putting every fingertip of ``centre + d*u + shape`` above
    the table; straight up if none is found."""
    low = shape[:, 2].min()
    for _ in range(64):
        u = rng.normal(size=3)
        u[2] = abs(u[2])
        u /= max(np.linalg.norm(u), 1e-9)
        if centre[2] + d * u[2] + low >= MIN_HEIGHT:
            return u
    return np.array([0.0, 0.0, 1.0])


def lead_in(data: MotionData, s: int, cfg: dict, rng: np.random.Generator, fps: float):
    """(fingertips [F, 5, 3], next-step labels [F, 5, 3], join frame j0) of one lead-in of sequence
    s: frames up to and without the clip's frame j0 (its label is the clip's j0)."""
    a, n = int(data.seq_start[s]), int(data.lengths[s])
    t_g = grasp_frame(data, s, float(cfg["lift_mm"]))
    j0 = int(rng.integers(0, max(1, min(t_g, n - 2)) + 1)) if n >= 2 else 0
    target = data.fingertips[a + j0].numpy().astype(np.float64)
    centre = data.object_pos[a + j0, int(data.seq_target[s])].numpy().astype(np.float64)
    shape = target - target.mean(0) + rng.normal(scale=float(rng.uniform(*cfg["shape_noise_m"])), size=(5, 3))
    d = float(rng.uniform(*cfg["distance_m"]))
    u = direction(rng, centre, shape, d)
    pts = centre + d * u + shape
    pts[:, 2] = np.maximum(pts[:, 2], MIN_HEIGHT)
    step = float(rng.uniform(*cfg["speed_mps"])) / fps      # the centroid's metres per frame
    p_lo, p_hi = cfg["pause_steps"]
    frames = [pts[None], hold(pts, int(rng.integers(p_lo, p_hi + 1)))]
    if rng.random() < float(cfg["retreat_fraction"]):
        away = pts + float(rng.uniform(*cfg["retreat_m"])) * u
        away[:, 2] = np.maximum(away[:, 2], MIN_HEIGHT)
        frames += [approach(pts, away, step), hold(away, int(rng.integers(p_lo, p_hi + 1)))]
        pts = away
    still = np.concatenate(frames)                         # the start, pauses and retreat
    path = approach(pts, target, step)[:-1]                # ... then on the way (its end is j0)
    labels = np.concatenate([np.stack([first_step(p, target, step) for p in still]),
                             np.concatenate([path[1:], target[None]]) if len(path) else np.zeros((0, 5, 3))])
    return np.concatenate([still, path]), labels, j0


def next_frames(f: torch.Tensor) -> torch.Tensor:
    """A sequence's own next-step labels: the next frame (the last frame's, never scored, itself)."""
    return torch.cat([f[1:], f[-1:]])


def add_lead_ins(data: MotionData, seqs: torch.Tensor, cfg: dict) -> tuple[MotionData, torch.Tensor]:
    """``data`` with ``cfg['copies']`` lead-ins of every sequence of ``seqs`` appended as training
    sequences, and the training sequences of the result (``seqs`` and the new ones)."""
    copies = int(cfg["copies"])
    if copies <= 0 or len(seqs) == 0:
        return data, seqs
    rng = np.random.default_rng(int(cfg["seed"]))
    fps = float(data.fps)
    fingers, labels, pos, quat, lengths, src = [], [], [], [], [], []
    for s in seqs.tolist():
        a, n = int(data.seq_start[s]), int(data.lengths[s])
        for _ in range(copies):
            lead, label, j0 = lead_in(data, s, cfg, rng, fps)
            clip = slice(a + j0, a + n)                  # the clip from the join frame on
            f = torch.cat([torch.as_tensor(lead, dtype=torch.float32), data.fingertips[clip]])
            labels.append(torch.cat([torch.as_tensor(label, dtype=torch.float32), next_frames(data.fingertips[clip])]))
            k = len(lead)
            pos.append(torch.cat([data.object_pos[a + j0].expand(k, -1, -1), data.object_pos[clip]]))
            quat.append(torch.cat([data.object_quat[a + j0].expand(k, -1, -1), data.object_quat[clip]]))
            fingers.append(f)
            lengths.append(len(f))
            src.append(s)
    src_t = torch.tensor(src, dtype=torch.long)
    start = torch.cat([data.seq_start, data.seq_start[-1] + torch.tensor(lengths).cumsum(0)])
    own = data.next_fingertips if data.next_fingertips is not None else torch.cat(
        [next_frames(data.fingertips[int(data.seq_start[q]):int(data.seq_start[q + 1])])
         for q in range(len(data.seq_goal))])
    new = replace(
        data, fingertips=torch.cat([data.fingertips, *fingers]), next_fingertips=torch.cat([own, *labels]), object_pos=torch.cat([data.object_pos, *pos]),
        object_quat=torch.cat([data.object_quat, *quat]), seq_start=start,
        seq_rows=torch.cat([data.seq_rows, data.seq_rows[src_t]]), seq_goal=torch.cat([data.seq_goal, data.seq_goal[src_t]]),
        seq_split=torch.cat([data.seq_split, torch.zeros(len(src), dtype=data.seq_split.dtype)]),
        seq_target=None if data.seq_target is None else torch.cat([data.seq_target, data.seq_target[src_t]]))
    first = len(data.seq_goal)
    return new, torch.cat([seqs, torch.arange(first, first + len(src))])
