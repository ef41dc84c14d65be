"""Rigid transforms, the canonical table frame, left->right mirroring and resampling.

Canonical frame ("table"), used by every trackrl stage and by the simulator:
  origin at the AprilTag on the table, z up, table surface at z = 0, metres.
It is the DexYCB AprilTag frame (X_tag = R_tag^T (X_m - t_tag)), rotated 180 deg about its x axis
when the tag's z axis points into the table (detected per sequence: the median height of the
objects' origins would be negative). The flip is recorded per sequence (``table_flipped``).

Quaternions are (w, x, y, z) inside trackrl; DexYCB stores (x, y, z, w) and is converted on read.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

# 180 deg about x: (x, y, z) -> (x, -y, -z).
FLIP_X = np.diag([1.0, -1.0, -1.0])
# Mirror across the table's y = 0 plane (left hand -> right hand).
MIRROR_Y = np.diag([1.0, -1.0, 1.0])


def parse_extrinsic(values, where: str) -> tuple[np.ndarray, np.ndarray]:
    """A DexYCB 3x4 row-major extrinsic (12 floats) -> (R [3,3], t [3]). ``where`` names the source."""
    from trackrl_core.errors import DataError

    a = np.asarray(values, dtype=np.float64)
    if a.shape != (12,) or not np.all(np.isfinite(a)):
        raise DataError(f"{where}: expected 12 finite floats (row-major 3x4), got {np.shape(values)}")
    m = a.reshape(3, 4)
    return m[:, :3], m[:, 3]


def apply(R: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """R x + t for points x [..., 3]."""
    return x @ R.T + t


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 3:4], q[..., :3]], axis=-1)


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def quat_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    q = np.asarray(q_wxyz, dtype=np.float64)
    return Rotation.from_quat(wxyz_to_xyzw(q.reshape(-1, 4))).as_matrix().reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrices [..., 3, 3] -> unit quaternions (w, x, y, z) with w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    q = xyzw_to_wxyz(Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat())
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def transform_poses(R: np.ndarray, t: np.ndarray, pos: np.ndarray, quat_wxyz: np.ndarray):
    """Left-multiply poses (pos [..., 3], quat [..., 4]) by the rigid transform (R, t)."""
    rot = quat_to_matrix(quat_wxyz)
    return apply(R, t, pos), matrix_to_quat(R @ rot)


def mirror_positions(x: np.ndarray) -> np.ndarray:
    """Reflect points across the table's y = 0 plane."""
    return x * np.array([1.0, -1.0, 1.0], dtype=x.dtype)


def mirror_quats(q_wxyz: np.ndarray) -> np.ndarray:
    """The rotation M R M with M = diag(1, -1, 1), i.e. (w, x, y, z) -> (w, -x, y, -z).

    This is the proper rotation that maps a mirrored object's axes onto the mirrored world. The
    object clouds themselves are NOT mirrored (a chiral copy of a mug is still drawn from the mug's
    mesh); for the mostly mirror-symmetric YCB objects this is close, and positions are exact."""
    return q_wxyz * np.array([1.0, -1.0, 1.0, -1.0], dtype=q_wxyz.dtype)


def resample_times(num_frames: int, src_fps: float, dst_fps: float) -> np.ndarray:
    """Source-frame coordinates (fractional indices) of the control-rate samples covering a
    ``num_frames``-long clip: u_j = j * src_fps / dst_fps for u_j <= num_frames - 1."""
    if num_frames < 1:
        return np.zeros(0)
    duration = (num_frames - 1) / src_fps
    n = int(np.floor(duration * dst_fps + 1e-9)) + 1
    return np.arange(n) * (src_fps / dst_fps)


def _split_index(u: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    i0 = np.clip(np.floor(u + 1e-9).astype(np.int64), 0, max(n - 2, 0))
    alpha = np.clip(u - i0, 0.0, 1.0)
    return i0, alpha


def resample_linear(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Linear interpolation of x [F, ...] at fractional frame indices u [N]."""
    n = x.shape[0]
    if n == 1:
        return np.repeat(x, len(u), axis=0)
    i0, a = _split_index(u, n)
    a = a.reshape((-1,) + (1,) * (x.ndim - 1))
    return (1 - a) * x[i0] + a * x[i0 + 1]


def resample_slerp(q_wxyz: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical interpolation of quaternions q [F, K, 4] (w, x, y, z) at fractional indices u."""
    F, K = q_wxyz.shape[:2]
    out = np.empty((len(u), K, 4))
    for k in range(K):
        if F == 1:
            out[:, k] = q_wxyz[0, k]
            continue
        rot = Rotation.from_quat(wxyz_to_xyzw(q_wxyz[:, k]))
        out[:, k] = xyzw_to_wxyz(Slerp(np.arange(F), rot)(np.clip(u, 0, F - 1)).as_quat())
    return np.where(out[..., :1] < 0, -out, out)


def interpolate_gaps(x: np.ndarray, present: np.ndarray) -> np.ndarray:
    """Fill frames where ``present`` is False by linear interpolation between present neighbours
    (along axis 0). The first and last frames must be present."""
    idx = np.arange(len(present))
    good = idx[present]
    flat = x.reshape(len(x), -1)
    out = np.empty_like(flat)
    for c in range(flat.shape[1]):
        out[:, c] = np.interp(idx, good, flat[present, c])
    return out.reshape(x.shape)
