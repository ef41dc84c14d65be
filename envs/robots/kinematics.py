"""Batched fingertip kinematics with pytorch-kinematics, built from the robot's own compiled model.

``KeypointKinematics(robot)`` walks the compiled MuJoCo model of the robot (the same model the
simulator runs) from the ``arm_base`` body, so there is no second robot description to drift.
``site_positions(q)`` gives the keypoint sites in the canonical table frame, ``keypoints(q)`` the
5 human slots (sites averaged per :meth:`RobotSpec.keypoint_matrix`). ``q`` is (B, n_joints) in
``robot.arm_joints + robot.hand_joints`` order.

pytorch-kinematics 0.10 + mujoco 4.0.1 work-around (docs/reference.md §7): its ``JOINT_TYPE_MAP`` is keyed by
``mjtJoint`` enums but looked up with ``np.int32`` joint types; we re-key it with plain ints.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytorch_kinematics as pk
import pytorch_kinematics.mjcf as pk_mjcf
import torch
from pytorch_kinematics import frame as pk_frame
from pytorch_kinematics import transforms as pk_tf

from envs.robots.spec import RobotSpec

pk_mjcf.JOINT_TYPE_MAP = {int(k): v for k, v in pk_mjcf.JOINT_TYPE_MAP.items()}

BASE_BODY = "arm_base"


def build_chain(model: mujoco.MjModel, root: str = BASE_BODY) -> pk.Chain:
    """A pytorch-kinematics chain of ``model`` rooted at body ``root`` (which must not be free)."""
    body = model.body(root)
    root_frame = pk_frame.Frame(body.name, link=pk_frame.Link(
        body.name, offset=pk_tf.Transform3d(rot=body.quat, pos=body.pos)), joint=pk_frame.Joint())
    pk_mjcf._build_chain_recurse(model, root_frame, body)
    return pk.Chain(root_frame)


class KeypointKinematics:
    """Batched FK of a robot's keypoint sites: joint angles -> table-frame positions."""

    def __init__(self, robot: RobotSpec, device="cpu", dtype=torch.float32,
                 model: mujoco.MjModel | None = None):
        model = model or robot.model
        self.robot = robot
        self.chain = build_chain(model).to(device=device, dtype=dtype)
        self.joint_names = robot.arm_joints + robot.hand_joints
        chain_joints = self.chain.get_joint_parameter_names()
        missing = set(chain_joints) - set(self.joint_names)
        if missing:
            raise ValueError(f"robot {robot.name}: chain joints {sorted(missing)} not in the spec")
        # Column of each chain joint in the (B, n_joints) input.
        self._perm = torch.tensor([self.joint_names.index(j) for j in chain_joints], device=device)
        self.sites = robot.keypoint_sites
        self.weights = torch.as_tensor(robot.keypoint_matrix(), device=device, dtype=dtype)
        # The chain root carries arm_base's pose in the world (table) frame already.
        world = model.body(BASE_BODY).parentid
        if world != 0:
            raise ValueError(f"{BASE_BODY} must be a child of the world body")

    def site_positions(self, q: torch.Tensor) -> torch.Tensor:
        """(B, n_sites, 3) keypoint-site positions in the table frame."""
        frames = self.chain.forward_kinematics(q[..., self._perm], frame_indices=None)
        return torch.stack([frames[s].get_matrix()[:, :3, 3] for s in self.sites], dim=1)

    def keypoints(self, q: torch.Tensor) -> torch.Tensor:
        """(B, 5, 3) human-slot keypoints (thumb, index, middle, ring, little)."""
        return torch.einsum("ks,bsd->bkd", self.weights, self.site_positions(q))


def mujoco_site_positions(robot: RobotSpec, q: np.ndarray) -> np.ndarray:
    """Reference: (B, n_sites, 3) keypoint sites from classic MuJoCo kinematics (for tests)."""
    m = robot.model
    d = mujoco.MjData(m)
    adr = [m.joint(j).qposadr[0] for j in robot.arm_joints + robot.hand_joints]
    sid = [m.site(s).id for s in robot.keypoint_sites]
    out = np.zeros((len(q), len(sid), 3))
    for b, qb in enumerate(q):
        d.qpos[:] = 0
        d.qpos[adr] = qb
        mujoco.mj_kinematics(m, d)
        out[b] = d.site_xpos[sid]
    return out
