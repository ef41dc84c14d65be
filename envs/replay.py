"""Pose a classic (host) MuJoCo copy of a TrackEnv scene from recorded rollout arrays.

The env simulates many worlds on mujoco-warp; to draw one of them (``mujoco.Renderer``, the
interactive viewer, Foxglove transforms) we copy its state into one ``MjModel``/``MjData`` pair:

    replay = HostReplay(env.mj_model, arrays["variant_geoms"])
    replay.pose(arrays, t, w)          # world w at step t (arrays: runners.rollout.Recorder)
    replay.data.xpos, replay.data.xquat, replay.keypoints(site_ids, weights)

Kinematics is a function of qpos, mocap poses and the per-world geom constants of the object slots
(which mesh a slot holds), so those are what the rollout records. The copy is private: writing
the slot fields never touches the env's model.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

VARIANT_FIELDS = ("geom_dataid", "geom_size", "geom_pos", "geom_quat")


class HostReplay:
    def __init__(self, model: mujoco.MjModel, variant_geoms=()):
        self.model = copy.deepcopy(model)
        self.data = mujoco.MjData(self.model)
        self.variant_geoms = np.asarray(variant_geoms, dtype=np.int64)

    def pose(self, arrays: dict, t: int, w: int) -> mujoco.MjData:
        """Set world ``w`` at step ``t`` of ``arrays`` and compute its kinematics."""
        m, d = self.model, self.data
        if arrays["qpos"].shape[-1] != m.nq:
            raise ValueError(f"recorded qpos has {arrays['qpos'].shape[-1]} entries, the model nq={m.nq}: "
                             f"the arrays come from another scene")
        if len(self.variant_geoms):
            for f in VARIANT_FIELDS:
                getattr(m, f)[self.variant_geoms] = arrays[f][t, w]
        d.qpos[:] = arrays["qpos"][t, w]
        if m.nmocap:
            d.mocap_pos[:] = arrays["mocap_pos"][t, w]
            d.mocap_quat[:] = arrays["mocap_quat"][t, w]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        return d

    def set_state(self, qpos, mocap_pos=None, mocap_quat=None, variants: dict | None = None) -> mujoco.MjData:
        """The same from one world's live values (the interactive viewer)."""
        arrays = {"qpos": np.asarray(qpos)[None, None]}
        if mocap_pos is not None:
            arrays["mocap_pos"] = np.asarray(mocap_pos)[None, None]
            arrays["mocap_quat"] = np.asarray(mocap_quat)[None, None]
        for f, v in (variants or {}).items():
            arrays[f] = np.asarray(v)[None, None]
        return self.pose(arrays, 0, 0)

    def keypoints(self, site_ids, weights) -> np.ndarray:
        """The robot's mapped fingertips [K, 3]: ``weights`` [K, S] @ the sites' positions [S, 3]."""
        return np.asarray(weights) @ self.data.site_xpos[np.asarray(site_ids)]

    def frames(self) -> tuple[np.ndarray, np.ndarray]:
        """Every body's pose in the world: positions [nbody, 3], quaternions (w, x, y, z) [nbody, 4]."""
        return self.data.xpos.copy(), self.data.xquat.copy()
