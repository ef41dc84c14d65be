"""From one raw sequence to clean control-rate clips: trim, fill or split hand gaps, mirror left
hands, resample.

Rules (``preprocess`` config):
* frames without a hand (DexYCB ``joint_3d`` all -1) at the start/end are trimmed;
* inner gaps of at most ``max_gap`` frames are filled by linear interpolation of the joints;
  longer gaps either split the sequence into clips (``long_gap: split``; clip n is named
  ``<subject>/<stamp>#n``) or skip it (``long_gap: skip``);
* clips shorter than ``min_frames`` source frames are dropped;
* left hands are mirrored across the table's y = 0 plane (``left_hand: mirror``; fingertip order
  stays thumb..little, see :func:`data_pipeline.frames.mirror_quats` for objects) or skipped;
* clips are resampled from the source rate to ``fps``: positions linearly, rotations by slerp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from data_pipeline import frames
from data_pipeline.dexycb import RawSequence, SequenceError
from data_pipeline.schema import FINGERTIP_JOINTS, MAX_OBJECTS, WRIST_JOINT


@dataclass
class Clip:
    name: str
    subject: str
    fingertips: np.ndarray    # [N, 5, 3]
    wrist: np.ndarray         # [N, 3]
    object_pos: np.ndarray    # [N, K, 3]
    object_quat: np.ndarray   # [N, K, 4] (w, x, y, z)
    object_ids: np.ndarray    # [K]
    goal: int
    mirrored: bool
    source_start_frame: int
    table_flipped: bool

    @property
    def num_frames(self) -> int:
        return len(self.wrist)


def hand_runs(present: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges of consecutive present frames."""
    edges = np.diff(np.concatenate([[0], present.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def clip_ranges(present: np.ndarray, max_gap: int, long_gap: str, where: str) -> list[tuple[int, int]]:
    """Source-frame ranges [start, stop) of the clips; short gaps stay inside (filled later)."""
    runs = hand_runs(present)
    if not runs:
        raise SequenceError(f"{where}: no frame has a hand (joint_3d all -1)", "no hand")
    ranges = [list(runs[0])]
    for start, stop in runs[1:]:
        gap = start - ranges[-1][1]
        if gap <= max_gap:
            ranges[-1][1] = stop
        elif long_gap == "skip":
            raise SequenceError(f"{where}: hand missing for {gap} frames (> preprocess.max_gap="
                                f"{max_gap})", "long hand gap")
        else:
            ranges.append([start, stop])
    return [(a, b) for a, b in ranges]


def process(seq: RawSequence, pre: dict, src_fps: float) -> list[Clip]:
    """Clips of one sequence; raises SequenceError (reason for the summary) to skip it."""
    if len(seq.object_ids) > MAX_OBJECTS:
        raise SequenceError(f"{seq.name}: {len(seq.object_ids)} objects (at most {MAX_OBJECTS})",
                            "too many objects")
    mirrored = seq.side == "left"
    if mirrored and pre["left_hand"] == "skip":
        raise SequenceError(f"{seq.name}: left hand (preprocess.left_hand=skip)", "left hand")
    keep = list(FINGERTIP_JOINTS) + [WRIST_JOINT]
    clips = []
    ranges = clip_ranges(seq.present, int(pre["max_gap"]), pre["long_gap"], seq.name)
    ranges = [(a, b) for a, b in ranges if b - a >= int(pre["min_frames"])]
    if not ranges:
        raise SequenceError(f"{seq.name}: no hand clip of at least preprocess.min_frames="
                            f"{pre['min_frames']} frames", "too short")
    for n, (a, b) in enumerate(ranges):
        joints = frames.interpolate_gaps(seq.joints[a:b][:, keep], seq.present[a:b])
        pos, quat = seq.object_pos[a:b], seq.object_quat[a:b]
        if mirrored:
            joints = frames.mirror_positions(joints)
            pos, quat = frames.mirror_positions(pos), frames.mirror_quats(quat)
        dst_fps = float(pre["fps"]) if pre.get("fps") else src_fps
        u = frames.resample_times(b - a, src_fps, dst_fps)
        joints = frames.resample_linear(joints, u)
        clips.append(Clip(
            name=seq.name + (f"#{n}" if len(ranges) > 1 else ""), subject=seq.subject,
            fingertips=joints[:, :5], wrist=joints[:, 5],
            object_pos=frames.resample_linear(pos, u), object_quat=frames.resample_slerp(quat, u),
            object_ids=seq.object_ids, goal=seq.goal, mirrored=mirrored, source_start_frame=int(a),
            table_flipped=seq.table_flipped))
    return clips
