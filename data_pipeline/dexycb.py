"""Reader of the raw DexYCB release layout (docs/reference.md §4; NVlabs dex-ycb-toolkit), nothing pre-converted.

    <root>/calibration/extrinsics_<stamp>/extrinsics.yml   {extrinsics: {<serial>|apriltag: [12]}, master}
    <root>/<YYYYMMDD>-subject-XX/<YYYYMMDD_HHMMSS>/meta.yml, pose.npz, <serial>/labels_%06d.npz
    <root>/models/<ycb_name>/textured_simple.obj

One camera's labels are read (``camera``: None/"master" = the calibration's master camera, an int =
index into meta.yml ``serials``, a string = a serial). Hand joints (``joint_3d``, that camera's
frame) and object poses (``pose.npz`` ``pose_y``, master frame) are mapped into the canonical table
frame of :mod:`data_pipeline.frames`. Problems confined to one sequence raise
:class:`SequenceError` (with a short ``reason`` for the summary); the caller skips or re-raises.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from data_pipeline import frames
from trackrl_core.errors import DataError
from trackrl_core.objects import DEXYCB_OBJECTS

SUBJECT_DIR = re.compile(r"^\d{8}-subject-\d+$")
NUM_JOINTS = 21


class SequenceError(DataError):
    """A problem confined to one sequence; ``reason`` is its short summary category."""

    def __init__(self, message: str, reason: str):
        super().__init__(message)
        self.reason = reason


@dataclass
class RawSequence:
    name: str                 # "<subject>/<stamp>"
    subject: str
    side: str                 # "right" | "left" (as recorded)
    joints: np.ndarray        # [F, 21, 3] float64, table frame; NaN where no hand
    present: np.ndarray       # [F] bool, hand labelled in this frame
    object_ids: np.ndarray    # [K] int64, DexYCB ids
    goal: int                 # ycb_ids[ycb_grasp_ind]
    object_pos: np.ndarray    # [F, K, 3] table frame
    object_quat: np.ndarray   # [F, K, 4] (w, x, y, z) object -> table
    table_flipped: bool       # the tag's z pointed into the table and was flipped


def find_sequences(root: str | Path) -> list[Path]:
    """Sequence folders ``<root>/<date>-subject-XX/<stamp>/`` in sorted order."""
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"DexYCB root {root} {'is a file' if root.exists() else 'does not exist'} (expected the "
                        f"raw release folder with calibration/ and <date>-subject-XX/ folders; set source.root)")
    subjects = sorted(p for p in root.iterdir() if p.is_dir() and SUBJECT_DIR.match(p.name))
    seqs = [s for subj in subjects for s in sorted(subj.iterdir()) if s.is_dir()]
    if not seqs:
        raise DataError(f"DexYCB root {root} holds no sequences (expected folders "
                        f"<YYYYMMDD>-subject-XX/<YYYYMMDD_HHMMSS>/ with meta.yml)")
    return seqs


def input_fingerprint(root: str | Path) -> str:
    """A hash of every file under ``root`` (relative path, size, mtime in ns), in sorted order: a
    changed, added or removed input file gives a new stage-1 cache key. Stats only, no reads."""
    import hashlib
    import os

    root = Path(root)
    h = hashlib.sha256()
    for folder, dirs, files in os.walk(root):
        dirs.sort()
        for name in sorted(files):
            p = Path(folder) / name
            st = p.stat()
            h.update(f"{p.relative_to(root).as_posix()}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


def _load_yaml(path: Path, missing: str, bad: str) -> dict:
    """A YAML mapping; ``missing``/``bad``: the skip reason of an absent / an unreadable file (counted apart)."""
    if not path.exists():
        raise SequenceError(f"{path}: file missing", missing)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        detail = e.strerror if isinstance(e, OSError) and e.strerror else str(e).splitlines()[0]
        raise SequenceError(f"{path}: unreadable ({type(e).__name__}: {detail})", bad) from e
    if not isinstance(data, dict):
        raise SequenceError(f"{path}: expected a YAML mapping", bad)
    return data


class DexYCBReader:
    def __init__(self, root: str | Path, camera: int | str | None = None):
        self.root = Path(root)
        self.camera = camera
        self._calib: dict[str, dict] = {}

    # -- calibration --------------------------------------------------------------------------
    def extrinsics(self, stamp: str, meta_path: Path) -> dict:
        """``{"master": serial, "cams": {serial: (R, t)}, "tag": (R, t)}`` of one calibration."""
        if stamp in self._calib:
            return self._calib[stamp]
        folder = self.root / "calibration" / f"extrinsics_{stamp}"
        if not folder.is_dir():
            raise SequenceError(f"{meta_path}: names calibration 'extrinsics: {stamp}' but the "
                                f"folder {folder} does not exist", "missing calibration")
        path = folder / "extrinsics.yml"
        data = _load_yaml(path, "missing calibration", "bad calibration")
        ext = data.get("extrinsics")
        if not isinstance(ext, dict) or "apriltag" not in ext or "master" not in data:
            raise SequenceError(f"{path}: expected keys 'extrinsics' (serial -> 12 floats, plus "
                                f"'apriltag') and 'master'", "bad calibration")
        try:
            cams = {str(k): frames.parse_extrinsic(v, f"{path} [{k}]") for k, v in ext.items()
                    if k != "apriltag"}
            tag = frames.parse_extrinsic(ext["apriltag"], f"{path} [apriltag]")
        except DataError as e:
            raise SequenceError(str(e), "bad calibration") from e
        calib = {"master": str(data["master"]), "cams": cams, "tag": tag}
        self._calib[stamp] = calib
        return calib

    def _serial(self, meta: dict, calib: dict, meta_path: Path) -> str:
        serials = [str(s) for s in meta.get("serials", [])]
        cam = self.camera
        if cam is None or cam == "master":
            serial = calib["master"]
        elif isinstance(cam, int) and str(cam) not in serials:  # an index (Hydra reads a
            if not 0 <= cam < len(serials):                     # serial as an int, too)
                raise SequenceError(f"{meta_path}: source.camera={cam} is neither a serial nor "
                                    f"an index into its {len(serials)} serials", "missing camera")
            serial = serials[cam]
        else:
            serial = str(cam)
        if serial not in calib["cams"]:
            raise SequenceError(f"{meta_path}: camera {serial} has no extrinsics in calibration "
                                f"{meta.get('extrinsics')}", "missing camera")
        return serial

    # -- one sequence -------------------------------------------------------------------------
    def read(self, seq_dir: str | Path) -> RawSequence:
        seq_dir = Path(seq_dir)
        meta_path = seq_dir / "meta.yml"
        meta = _load_yaml(meta_path, "missing meta.yml", "bad meta.yml")
        for key in ("num_frames", "extrinsics", "ycb_ids", "ycb_grasp_ind", "mano_sides"):
            if key not in meta:
                raise SequenceError(f"{meta_path}: missing key '{key}'", "bad meta.yml")
        try:
            num_frames = int(meta["num_frames"])
        except (TypeError, ValueError):
            raise SequenceError(f"{meta_path}: num_frames={meta['num_frames']!r} is not a number", "bad meta.yml") from None
        if num_frames < 1:   # not "bad poses" later: there is nothing to read
            raise SequenceError(f"{meta_path}: num_frames={num_frames}: the sequence has no frames", "no frames")
        ids = [int(i) for i in meta["ycb_ids"]]
        bad = [i for i in ids if i not in DEXYCB_OBJECTS]
        if bad or not ids:
            raise SequenceError(f"{meta_path}: unknown ycb id(s) {bad or ids} in ycb_ids "
                                f"(expected DexYCB ids 1-21)", "unknown object id")
        grasp = int(meta["ycb_grasp_ind"])
        if not 0 <= grasp < len(ids):
            raise SequenceError(f"{meta_path}: ycb_grasp_ind {grasp} is outside ycb_ids "
                                f"(length {len(ids)})", "bad meta.yml")
        sides = list(meta["mano_sides"])
        if len(sides) != 1 or sides[0] not in ("right", "left"):
            raise SequenceError(f"{meta_path}: expected mano_sides [right] or [left], got {sides}",
                                "unsupported hands")
        calib = self.extrinsics(str(meta["extrinsics"]), meta_path)
        serial = self._serial(meta, calib, meta_path)

        joints_cam = self._read_joints(seq_dir / serial, num_frames)
        present = ~np.all(joints_cam == -1, axis=(1, 2))
        R_c, t_c = calib["cams"][serial]
        R_tag, t_tag = calib["tag"]
        # camera -> master -> tag: X_tag = R_tag^T (R_c X_c + t_c - t_tag)
        R = R_tag.T @ R_c
        t = R_tag.T @ (t_c - t_tag)
        joints = np.where(present[:, None, None], frames.apply(R, t, joints_cam.astype(np.float64)),
                          np.nan)

        pos_m, quat_m = self._read_poses(seq_dir / "pose.npz", num_frames, len(ids))
        pos, quat = frames.transform_poses(R_tag.T, -R_tag.T @ t_tag, pos_m, quat_m)
        flipped = bool(np.median(pos[..., 2]) < 0)
        if flipped:
            joints = frames.apply(frames.FLIP_X, np.zeros(3), joints)
            pos, quat = frames.transform_poses(frames.FLIP_X, np.zeros(3), pos, quat)
        return RawSequence(name=f"{seq_dir.parent.name}/{seq_dir.name}", subject=seq_dir.parent.name,
                           side=sides[0], joints=joints, present=present,
                           object_ids=np.asarray(ids, np.int64), goal=ids[grasp],
                           object_pos=pos, object_quat=quat, table_flipped=flipped)

    @staticmethod
    def _read_joints(cam_dir: Path, num_frames: int) -> np.ndarray:
        if not cam_dir.is_dir():
            raise SequenceError(f"{cam_dir}: camera folder missing (expected labels_%06d.npz "
                                f"for {num_frames} frames)", "missing labels")
        out = np.empty((num_frames, NUM_JOINTS, 3), np.float32)
        for f in range(num_frames):
            path = cam_dir / f"labels_{f:06d}.npz"
            try:
                with np.load(path, allow_pickle=False) as z:
                    if "joint_3d" not in z.files:
                        raise SequenceError(f"{path}: no 'joint_3d' array (expected float32 "
                                            f"[1, 21, 3]; has {z.files})", "bad labels")
                    j = z["joint_3d"]
            except FileNotFoundError:
                raise SequenceError(f"{path}: labels file missing (meta.yml says {num_frames} "
                                    f"frames)", "missing labels") from None
            except SequenceError:
                raise
            except Exception as e:
                raise SequenceError(f"{path}: unreadable npz ({type(e).__name__}: {e})",
                                    "bad labels") from e
            if j.shape != (1, NUM_JOINTS, 3):
                raise SequenceError(f"{path}: joint_3d has shape {j.shape}, expected "
                                    f"[1, 21, 3]", "bad labels")
            if not np.isfinite(j).all():   # a frame without a hand is all -1, never NaN/inf
                raise SequenceError(f"{path}: joint_3d holds NaN/inf ({int((~np.isfinite(j)).sum())} "
                                    f"values)", "non-finite joints")
            out[f] = j[0]
        return out

    @staticmethod
    def _read_poses(path: Path, num_frames: int, num_objects: int):
        """pose_y [F, K, 7] (qx, qy, qz, qw, tx, ty, tz) in the master frame -> (pos, quat wxyz);
        frames where an object is missing ([0,0,0,1,0,0,0]) take the nearest valid pose."""
        try:
            with np.load(path, allow_pickle=False) as z:
                pose = z["pose_y"].astype(np.float64)
        except FileNotFoundError:
            raise SequenceError(f"{path}: pose.npz missing", "missing poses") from None
        except Exception as e:
            raise SequenceError(f"{path}: no readable 'pose_y' ({type(e).__name__}: {e})",
                                "bad poses") from e
        if pose.shape != (num_frames, num_objects, 7):
            raise SequenceError(f"{path}: pose_y has shape {pose.shape}, expected "
                                f"[{num_frames}, {num_objects}, 7]", "bad poses")
        if not np.isfinite(pose).all():   # a missing pose is [0,0,0,1,0,0,0], never NaN/inf
            bad = np.nonzero(~np.isfinite(pose).all(axis=(1, 2)))[0]
            raise SequenceError(f"{path}: pose_y holds NaN/inf in {len(bad)} frame(s) (first: {bad[0]})",
                                "non-finite poses")
        missing = np.all(pose == np.array([0, 0, 0, 1, 0, 0, 0.0]), axis=-1)
        for k in range(num_objects):
            if missing[:, k].all():
                raise SequenceError(f"{path}: object {k} has no pose in any frame", "bad poses")
            if missing[:, k].any():
                idx = np.arange(num_frames)
                good = idx[~missing[:, k]]
                nearest = good[np.abs(idx[:, None] - good[None]).argmin(1)]
                pose[:, k] = pose[nearest, k]
        quat = frames.xyzw_to_wxyz(pose[..., :4])
        norm = np.linalg.norm(quat, axis=-1, keepdims=True)
        if (norm < 1e-6).any():   # a zero quaternion would become NaN below
            raise SequenceError(f"{path}: pose_y has a zero quaternion in "
                                f"{int((norm < 1e-6).sum())} pose(s)", "bad poses")
        quat /= norm
        return pose[..., 4:], quat
