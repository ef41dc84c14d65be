"""Stage-2 view of the ``human_motion`` artifact: loading, training windows, augmentation.

Reads exactly the schema of :mod:`data_pipeline.schema` (version 1): ``motion.npz`` (fingertips,
object poses, per-sequence object ids / goal / split) and ``objects.npz`` (object-frame clouds).

Windows. A window is (sequence, start) and spans ``W`` steps. Because the predictor's output at a
step depends on the last R = layers*(L-1)+1 steps of its stream (``ModelConfig.receptive_field``),
a position is scored only if the window holds that whole history: the window starts at the
sequence start (then every position is exact, including the first L-1 where the stream is still
short, as right after a reset in the RL loop) or the position is at least R-1 steps into the
window. :func:`tile_windows` tiles each sequence so that every position with a target is scored
exactly once per epoch.

Augmentation keeps the scene physically consistent: one rotation about z (around the scene's
object centroid) and one table-plane translation per window, applied to keypoints, targets and
clouds alike; optional cloud noise and random static distractor objects (released code). Input
keypoint noise is added in the training loop, to inputs only, never to targets.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from data_pipeline import schema
from trackrl_core.artifacts import Artifact
from trackrl_core.errors import ArtifactError, ConfigError, DataError

# the arrays of motion.npz this stage reads (seq_mirrored is for people, not for Π_h)
_READ = ("fingertips", "wrist", "object_pos", "object_quat", "seq_start", "seq_object_ids", "seq_goal",
         "seq_split")


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(w, x, y, z) quaternions [..., 4] -> rotation matrices [..., 3, 3] (normalised first)."""
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).view(*q.shape[:-1], 3, 3)


@dataclass
class MotionData:
    fingertips: torch.Tensor    # [T, 5, 3]
    object_pos: torch.Tensor    # [T, K, 3]
    object_quat: torch.Tensor   # [T, K, 4]
    seq_start: torch.Tensor     # [S+1]
    seq_rows: torch.Tensor      # [S, K] row into points, -1 = padding
    seq_goal: torch.Tensor      # [S]
    seq_split: torch.Tensor     # [S]
    points: torch.Tensor        # [M, P, 3]
    fps: float
    source: str
    seq_target: torch.Tensor | None = None   # [S] object slot of the goal (grasped) object
    # [T, 5, 3] the next-step label of every frame where it is not the next frame (lead-ins'
    # corrective targets, predictor/lead_in.py); None: the next frame everywhere
    next_fingertips: torch.Tensor | None = None

    @property
    def lengths(self) -> torch.Tensor:
        return self.seq_start[1:] - self.seq_start[:-1]

    def sequences(self, split: int) -> torch.Tensor:
        return torch.nonzero(self.seq_split == split).flatten()

    def to(self, device) -> "MotionData":
        return replace(self, **{k: getattr(self, k).to(device) for k in
                                ("fingertips", "object_pos", "object_quat", "seq_start", "seq_rows",
                                 "seq_goal", "seq_split", "points", "seq_target", "next_fingertips")
                                if getattr(self, k) is not None})


def open_motion(path_or_artifact) -> Artifact:
    if isinstance(path_or_artifact, Artifact):
        art = path_or_artifact
        if art.meta.stage != schema.STAGE or art.meta.schema_version != schema.SCHEMA_VERSION:
            raise ArtifactError(f"{art.path}: is a '{art.meta.stage}' v{art.meta.schema_version} artifact, "
                                f"the predictor reads '{schema.STAGE}' v{schema.SCHEMA_VERSION}")
        return art
    return Artifact(Path(path_or_artifact), stage=schema.STAGE, schema_version=schema.SCHEMA_VERSION)


def load_motion(path_or_artifact) -> MotionData:
    """Validate and load a human_motion artifact (one ArtifactError naming the file and the field)."""
    art = open_motion(path_or_artifact)
    m = art.arrays(schema.MOTION_ATTACHMENT)
    o = art.arrays(schema.OBJECTS_ATTACHMENT)
    where = f"{art.path} ({schema.MOTION_ATTACHMENT})"
    for k in _READ:
        nd = schema.MOTION_NDIM[k]
        if k not in m:
            raise ArtifactError(f"{where}: missing array '{k}' (schema v{schema.SCHEMA_VERSION})")
        if m[k].ndim != nd:
            raise ArtifactError(f"{where}: '{k}' has {m[k].ndim} dims, expected {nd}")
    for k in ("ids", "points"):
        if k not in o:
            raise ArtifactError(f"{art.path} ({schema.OBJECTS_ATTACHMENT}): missing array '{k}'")
    t, s = m["fingertips"].shape[0], m["seq_goal"].shape[0]
    if m["fingertips"].shape[1:] != (5, 3):
        raise ArtifactError(f"{where}: fingertips shape {m['fingertips'].shape}, expected [T, 5, 3]")
    start = m["seq_start"].astype(np.int64)
    if start.shape != (s + 1,) or start[0] != 0 or start[-1] != t or np.any(np.diff(start) < 0):
        raise ArtifactError(f"{where}: seq_start must be [S+1] increasing from 0 to T={t}")
    k_obj = m["object_pos"].shape[1]
    if m["object_pos"].shape != (t, k_obj, 3) or m["object_quat"].shape != (t, k_obj, 4) \
            or m["seq_object_ids"].shape != (s, k_obj):
        raise ArtifactError(f"{where}: object_pos/object_quat/seq_object_ids shapes disagree "
                            f"({m['object_pos'].shape}, {m['object_quat'].shape}, {m['seq_object_ids'].shape})")
    row_of = {int(i): r for r, i in enumerate(o["ids"])}
    ids = m["seq_object_ids"].astype(np.int64)
    missing = sorted({int(i) for i in ids.flat if i != 0 and int(i) not in row_of})
    if missing:
        raise ArtifactError(f"{art.path}: object ids {missing} used by sequences have no cloud in {schema.OBJECTS_ATTACHMENT}")
    rows = np.vectorize(lambda i: row_of.get(int(i), -1) if i != 0 else -1, otypes=[np.int64])(ids) \
        if ids.size else ids
    fps = float(((art.meta.config or {}).get("preprocess") or {}).get("fps", 20.0))
    f32 = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32))  # noqa: E731
    i64 = lambda a: torch.as_tensor(np.asarray(a, dtype=np.int64))  # noqa: E731
    # the goal object's slot: its id among the scene's (the first match; slot 0 if it is absent)
    target = (ids == m["seq_goal"].astype(np.int64)[:, None]).argmax(1) if ids.size else np.zeros(s, np.int64)
    return MotionData(f32(m["fingertips"]), f32(m["object_pos"]), f32(m["object_quat"]), i64(start),
                      i64(rows), i64(m["seq_goal"]), i64(m["seq_split"]), f32(o["points"]), fps,
                      str(art.path), i64(target))


def check_trainable(data: MotionData, context: int) -> torch.Tensor:
    """The training sequences, or one clear error if there is nothing to learn from."""
    train = data.sequences(0)
    if train.numel() == 0:
        raise DataError(f"{data.source}: the training split is empty (no sequence has seq_split == 0)")
    longest = int(data.lengths[train].max())
    if longest <= context:
        raise ConfigError(f"predictor.model.context={context} is longer than every training sequence "
                          f"(longest has {longest} steps; a full context plus a target needs "
                          f"{context + 1}): lower predictor.model.context")
    return train


def tile_windows(data: MotionData, seqs: torch.Tensor, window: int, receptive: int) -> torch.Tensor:
    """[Nw, 2] (sequence, start): windows scoring every target position of ``seqs`` exactly once."""
    stride = window - receptive + 1
    out = []
    for s in seqs.tolist():
        last = int(data.lengths[s]) - 2            # last position that has a target
        if last < 0:
            continue
        out.append((s, 0))
        end, start = window - 1, 0                 # last scored position so far
        if end < last and stride < 1:
            raise ConfigError(f"predictor.train.window={window} must be >= the receptive field "
                              f"{receptive} (layers*(context-1)+1) for sequences longer than a window")
        while end < last:
            start += stride
            out.append((s, start))
            end = start + window - 1
    return torch.tensor(out, dtype=torch.long).view(-1, 2)


@dataclass
class Batch:
    kp: torch.Tensor         # [B, W, 5, 3] input fingertips
    target: torch.Tensor     # [B, W, 5, 3] fingertips one step later
    prev: torch.Tensor       # [B, W, 5, 3] fingertips one step earlier (constant-velocity baseline)
    clouds: torch.Tensor     # [B, W, K, P, 3]
    obj_mask: torch.Tensor   # [B, W, K]
    label: torch.Tensor      # [B]
    timestep: torch.Tensor   # [B, W] step index in the sequence
    score: torch.Tensor      # [B, W] positions that count (target exists, full stream history)
    has_prev: torch.Tensor   # [B, W]
    target_slot: torch.Tensor | None = None   # [B] object slot of the goal object


def clouds_at(data: MotionData, frames: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
    """Object clouds at ``frames`` [...] for object rows [B, K] -> [..., K, P, 3]."""
    pts = data.points[rows.clamp_min(0)]                                  # [B, K, P, 3]
    rot = quat_to_matrix(data.object_quat[frames])                        # [B, W, K, 3, 3]
    extra = frames.dim() - 1
    pts = pts.view(pts.shape[0], *([1] * extra), *pts.shape[1:])
    return torch.einsum("...kij,...kpj->...kpi", rot, pts) + data.object_pos[frames].unsqueeze(-2)


def gather(data: MotionData, windows: torch.Tensor, window: int, receptive: int) -> Batch:
    seq, start = windows[:, 0], windows[:, 1]
    n = data.lengths[seq][:, None]
    i = torch.arange(window, device=seq.device)
    pos = start[:, None] + i
    base = data.seq_start[seq][:, None]
    frame = base + torch.minimum(pos, n - 1)
    rows = data.seq_rows[seq]
    score = (pos + 1 < n) & ((start == 0)[:, None] | (i >= receptive - 1)[None])
    return Batch(
        kp=data.fingertips[frame], target=data.fingertips[base + torch.minimum(pos + 1, n - 1)]
        if data.next_fingertips is None else data.next_fingertips[frame],
        prev=data.fingertips[base + (pos - 1).clamp(0, None).minimum(n - 1)], clouds=clouds_at(data, frame, rows),
        obj_mask=(rows >= 0)[:, None].expand(-1, window, -1).clone(), label=data.seq_goal[seq],
        timestep=pos, score=score, has_prev=(pos >= 1) & (pos + 1 < n),
        target_slot=None if data.seq_target is None else data.seq_target[seq])


def augment(b: Batch, data: MotionData, gen: torch.Generator, *, rotate_z: float, translate_xy: float,
            cloud_noise: float, random_distractors: int, object_subsample: int | None = None) -> Batch:
    """Scene-consistent random rotation about z + table-plane shift, object subsampling,
    distractors, cloud noise."""
    bs, dev = b.kp.shape[0], b.kp.device
    if object_subsample is not None:
        b = _subsample_objects(b, gen, int(object_subsample))
    if random_distractors > 0:
        b = _add_distractors(b, data, gen, random_distractors)
    u = lambda *s: torch.rand(*s, generator=gen, device=dev)  # noqa: E731
    theta = (2 * u(bs) - 1) * rotate_z
    shift = torch.zeros(bs, 3, device=dev)
    shift[:, :2] = (2 * u(bs, 2) - 1) * translate_xy
    c, s = torch.cos(theta), torch.sin(theta)
    rot = torch.zeros(bs, 3, 3, device=dev)
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    # pivot: centroid of the real objects at the window's first step (keeps the scene on the table)
    m0 = b.obj_mask[:, 0].float()
    centre = (b.clouds[:, 0].mean(-2) * m0[..., None]).sum(1) / m0.sum(1, keepdim=True).clamp_min(1)
    centre[:, 2] = 0

    def tf(x):  # [B, ..., 3]
        v = x.shape
        x = x.reshape(bs, -1, 3) - centre[:, None]
        return (torch.einsum("bij,bnj->bni", rot, x) + centre[:, None] + shift[:, None]).view(v)

    clouds = tf(b.clouds)
    if cloud_noise > 0:
        clouds = clouds + cloud_noise * torch.randn(clouds.shape, generator=gen, device=dev)
    return replace(b, kp=tf(b.kp), target=tf(b.target), prev=tf(b.prev), clouds=clouds)


def _subsample_objects(b: Batch, gen: torch.Generator, max_others: int) -> Batch:
    """Keep the goal object and a uniform 0..``max_others`` of the scene's other objects per window
    (the released code: the target plus 0-2 random others); the rest become padding."""
    if b.target_slot is None:
        raise ConfigError("predictor.train.object_subsample needs the goal object's slot (seq_target)")
    bs, w, k = b.obj_mask.shape
    dev = b.kp.device
    real = b.obj_mask[:, 0]
    r = torch.rand(bs, k, generator=gen, device=dev)
    is_target = torch.arange(k, device=dev)[None] == b.target_slot[:, None]
    r = torch.where(is_target, torch.full_like(r, -1.0), torch.where(real, r, torch.full_like(r, 2.0)))
    rank = r.argsort(1).argsort(1)                                         # 0 = the target
    want = torch.randint(0, max_others + 1, (bs,), generator=gen, device=dev)
    keep = (rank <= want[:, None]) & real
    return replace(b, obj_mask=b.obj_mask & keep[:, None])


def _add_distractors(b: Batch, data: MotionData, gen: torch.Generator, max_n: int) -> Batch:
    """Fill up to ``max_n`` empty object slots per window with a random object, static, in a pose
    taken from a random real frame of the data and shifted up to 15 cm on the table."""
    bs, w, k = b.obj_mask.shape
    dev = b.kp.device
    free = ~b.obj_mask[:, 0]
    want = torch.randint(0, max_n + 1, (bs,), generator=gen, device=dev)
    rank = free.long().cumsum(1)
    add = free & (rank <= want[:, None])                                   # [B, K]
    if not bool(add.any()):
        return b
    valid_tk = torch.nonzero(data.object_pos.abs().sum(-1) > 0)             # real (frame, slot) poses
    pick = valid_tk[torch.randint(0, valid_tk.shape[0], (bs, k), generator=gen, device=dev)]
    pos = data.object_pos[pick[..., 0], pick[..., 1]].clone()              # [B, K, 3]
    pos[..., :2] += (2 * torch.rand(bs, k, 2, generator=gen, device=dev) - 1) * 0.15
    rot = quat_to_matrix(data.object_quat[pick[..., 0], pick[..., 1]])
    row = torch.randint(0, data.points.shape[0], (bs, k), generator=gen, device=dev)
    cloud = torch.einsum("bkij,bkpj->bkpi", rot, data.points[row]) + pos[:, :, None]
    clouds = torch.where(add[:, None, :, None, None], cloud[:, None], b.clouds)
    return replace(b, clouds=clouds, obj_mask=b.obj_mask | add[:, None])


def normalization_stats(data: MotionData, seqs: torch.Tensor):
    """Per-axis mean/std of fingertip positions and of one-step displacements on ``seqs``."""
    frames, deltas = [], []
    for s in seqs.tolist():
        a, e = int(data.seq_start[s]), int(data.seq_start[s + 1])
        f = data.fingertips[a:e]
        frames.append(f.reshape(-1, 3))
        deltas.append((f[1:] - f[:-1]).reshape(-1, 3))
    f, d = torch.cat(frames), torch.cat(deltas)
    if not (torch.isfinite(f).all() and torch.isfinite(d).all()):
        raise DataError(f"{data.source}: non-finite fingertip positions in the training split")
    return f.mean(0), f.std(0), d.pow(2).mean(0).sqrt()


__all__ = ["MotionData", "Batch", "load_motion", "open_motion", "tile_windows", "gather", "augment",
           "normalization_stats", "check_trainable", "clouds_at", "quat_to_matrix"]
