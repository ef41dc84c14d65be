"""Kinematic retargeting: human fingertip (+ wrist) motion -> robot joint trajectories (``retargeted.mcap``).

The demonstrations of the retargeting + DAPG baseline (:mod:`runners.dapg`). For every human sequence
of the stage-1 artifact, batched gradient IK with pytorch-kinematics (the robot's own compiled model,
:class:`envs.robots.kinematics.KeypointKinematics`) finds joint angles q_t (arm + hand, the env's
``arm_joints + hand_joints`` order) minimising, over all frames of all sequences at once::

    sum_t  sum_k ||FK_k(q_t) - f^h_{t,k}||^2                 5 fingertip slots (robot keypoint map)
         + palm_weight  * ||palm(q_t) - wrist^h_t||^2          wrist -> palm (orients the hand)
         + smooth_weight * ||q_{t+1} - q_t||^2                 within a sequence

q is inside the joint limits by construction (q = lo + (hi - lo) * sigmoid(z)); coupled joints
(SVH) are ``k * leader`` (only leaders are free). Adam from the robot's home pose.

Stage boundary — ``<artifacts_dir>/retargeted/<key>/retargeted.mcap``, stage ``retargeted``, schema
version 1, cached by key on (``ik`` config, robot config, human_motion digest):

* metadata ``trackrl``: config {ik, robot, human_motion key}, upstream {"human_motion": digest}
* attachment ``demos.npz`` (T frames of S sequences, the order of ``motion.npz``):
    qpos        float32 [T, n_q]   retargeted joints (arm_joints + hand_joints)
    qvel        float32 [T, n_q]   backward finite difference at ``fps`` (0 at a sequence's start)
    ctrl        float32 [T, n_a]   servo targets of the robot's actuators (arm then hand) = their joints' q
    palm_pos    float32 [T, 3]     palm body position, table frame (MuJoCo kinematics, as the env)
    palm_quat   float32 [T, 4]     palm body quaternion (w, x, y, z), as the env's ``palm_quat``
    fingertips  float32 [T, 5, 3]  the robot's mapped keypoints at q (MuJoCo kinematics)
    error_mm    float32 [T]        mean fingertip error over the 5 slots (mm)
    object_pos, object_quat, seq_start, seq_object_ids, seq_goal, seq_split   copied from motion.npz
    seq_error_mm float32 [S]       per-sequence mean fingertip error (mm)
    fps         float64 []         frame rate (the stage-1 control rate)
* attachment ``objects.npz``: copied from the human_motion artifact
* JSON ``/summary``: robot, frames, sequences, error_mm {mean, median, p95, max}, iterations, wall_s
* JSON ``/sequences``: per sequence {index, num_frames, error_mm}

``python -m trackrl.retarget robot=xhand`` (conf/retarget.yaml) writes it; the DAPG runner finds or
builds the same artifact through :func:`retargeted_artifact`.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
import torch

from trackrl_core.artifacts import Artifact, ArtifactWriter
from trackrl_core.cache import artifacts_dir, cache_key, cached
from trackrl_core.errors import ConfigError, DataError
from trackrl_core.schemas import INT, NUM, STR, obj
from trackrl_core.stage import to_dict

STAGE = "retargeted"
SCHEMA_VERSION = 1
DEMOS = "demos.npz"
SEQUENCE_SCHEMA = obj({"index": INT, "num_frames": INT, "error_mm": NUM}, title="one retargeted sequence")
SUMMARY_SCHEMA = obj({"robot": STR, "frames": INT, "sequences": INT,
                      "error_mm": obj({"mean": NUM, "median": NUM, "p95": NUM, "max": NUM}),
                      "iterations": INT, "wall_s": NUM}, title="fingertip error of the IK retargeting")
IK_DEFAULTS = {"iterations": 1000, "lr": 0.05, "palm_weight": 0.02, "smooth_weight": 0.1,
               "chunk_frames": 20000}


def joint_limits(robot) -> tuple[np.ndarray, np.ndarray]:
    m = robot.model
    lo, hi = [], []
    for j in robot.arm_joints + robot.hand_joints:
        jid = m.joint(j).id
        r = m.jnt_range[jid] if m.jnt_limited[jid] else (-np.pi, np.pi)
        lo.append(r[0])
        hi.append(r[1])
    return np.asarray(lo), np.asarray(hi)


class JointMap:
    """Free (leader) variables -> full joint vector, with couplings ``follower = k * leader``."""

    def __init__(self, robot, device, dtype=torch.float32) -> None:
        names = robot.arm_joints + robot.hand_joints
        followers = {f: (names.index(ld), float(k)) for f, ld, k in robot.couplings}
        self.free = [i for i, n in enumerate(names) if n not in followers]
        self.follow = [(names.index(f), i, k) for f, (i, k) in followers.items()]
        lo, hi = joint_limits(robot)
        self.lo = torch.as_tensor(lo[self.free], dtype=dtype, device=device)
        self.hi = torch.as_tensor(hi[self.free], dtype=dtype, device=device)
        self.full_lo = torch.as_tensor(lo, dtype=dtype, device=device)
        self.full_hi = torch.as_tensor(hi, dtype=dtype, device=device)
        self.n = len(names)

    def to_z(self, q_free: torch.Tensor) -> torch.Tensor:
        u = ((q_free - self.lo) / (self.hi - self.lo)).clamp(1e-3, 1 - 1e-3)
        return torch.log(u) - torch.log1p(-u)

    def to_q(self, z: torch.Tensor) -> torch.Tensor:
        free = self.lo + (self.hi - self.lo) * torch.sigmoid(z)
        q = torch.zeros(*z.shape[:-1], self.n, dtype=z.dtype, device=z.device)
        q[..., self.free] = free
        for f, i, k in self.follow:
            q[..., f] = k * q[..., i]
        return torch.minimum(torch.maximum(q, self.full_lo), self.full_hi)


def solve_ik(robot, fingertips: np.ndarray, wrist: np.ndarray, seq_start: np.ndarray, ik: dict,
             device="cpu") -> np.ndarray:
    """[T, n_q] joint trajectories for all frames (see module docstring); chunked by sequences."""
    from envs.robots.kinematics import KeypointKinematics

    ik = {**IK_DEFAULTS, **(ik or {})}
    kin = KeypointKinematics(robot, device=device)
    jm = JointMap(robot, device)
    names = robot.arm_joints + robot.hand_joints
    home = torch.tensor([robot.home_qpos.get(n, 0.0) for n in names], device=device)
    out = np.zeros((len(fingertips), len(names)), np.float32)
    bounds, first = [], 0
    for s in range(len(seq_start) - 1):  # group whole sequences into chunks of <= chunk_frames frames
        if seq_start[s + 1] - seq_start[first] > int(ik["chunk_frames"]) and s > first:
            bounds.append((first, s))
            first = s
    bounds.append((first, len(seq_start) - 1))
    for a, b in bounds:
        lo, hi = int(seq_start[a]), int(seq_start[b])
        tips = torch.as_tensor(fingertips[lo:hi], dtype=torch.float32, device=device)
        palm_target = torch.as_tensor(wrist[lo:hi], dtype=torch.float32, device=device)
        # pairs (t, t+1) inside one sequence, for the smoothness term
        same = torch.ones(hi - lo - 1, dtype=torch.bool, device=device)
        inner = torch.as_tensor(seq_start[a + 1:b] - lo - 1, device=device, dtype=torch.long)
        same[inner[(inner >= 0) & (inner < hi - lo - 1)]] = False
        z = jm.to_z(home[jm.free]).repeat(hi - lo, 1).clone().requires_grad_(True)
        opt = torch.optim.Adam([z], lr=float(ik["lr"]))
        for _ in range(int(ik["iterations"])):
            q = jm.to_q(z)
            frames = kin.chain.forward_kinematics(q[:, kin._perm])
            sites = torch.stack([frames[s].get_matrix()[:, :3, 3] for s in kin.sites], dim=1)
            kp = torch.einsum("ks,bsd->bkd", kin.weights, sites)
            palm = frames[robot.palm_body].get_matrix()[:, :3, 3]
            loss = (kp - tips).square().sum((1, 2)).mean()
            loss = loss + float(ik["palm_weight"]) * (palm - palm_target).square().sum(-1).mean()
            if len(same):
                dq = (q[1:] - q[:-1]).square().sum(-1)
                loss = loss + float(ik["smooth_weight"]) * (dq * same).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            out[lo:hi] = jm.to_q(z).cpu().numpy()
    return out


def mujoco_kinematics(robot, qpos: np.ndarray) -> dict[str, np.ndarray]:
    """Palm pose and mapped keypoints at ``qpos`` [T, n_q] with classic MuJoCo (the env's numbers)."""
    m = robot.model
    d = mujoco.MjData(m)
    adr = [m.joint(j).qposadr[0] for j in robot.arm_joints + robot.hand_joints]
    sid = [m.site(s).id for s in robot.keypoint_sites]
    palm = m.body(robot.palm_body).id
    w = robot.keypoint_matrix()
    out = {"palm_pos": np.zeros((len(qpos), 3), np.float32), "palm_quat": np.zeros((len(qpos), 4), np.float32),
           "fingertips": np.zeros((len(qpos), 5, 3), np.float32)}
    for t, q in enumerate(qpos):
        d.qpos[:] = m.qpos0
        d.qpos[adr] = q
        mujoco.mj_kinematics(m, d)
        out["palm_pos"][t], out["palm_quat"][t] = d.xpos[palm], d.xquat[palm]
        out["fingertips"][t] = w @ d.site_xpos[sid]
    return out


def actuator_joint_index(robot) -> list[int]:
    """Index (in arm_joints + hand_joints) of the joint each actuator drives."""
    m = robot.model
    names = robot.arm_joints + robot.hand_joints
    return [names.index(m.joint(m.actuator(a).trnid[0]).name) for a in robot.actuators]


def retarget_motion(robot, motion: dict, ik: dict, fps: float, device="cpu") -> dict[str, np.ndarray]:
    """All of ``demos.npz`` from ``motion.npz`` arrays (see module docstring)."""
    seq_start = motion["seq_start"].astype(np.int64)
    if len(seq_start) < 2:
        raise DataError("human_motion holds no sequences: nothing to retarget")
    qpos = solve_ik(robot, motion["fingertips"], motion["wrist"], seq_start, ik, device)
    kin = mujoco_kinematics(robot, qpos)
    qvel = np.zeros_like(qpos)
    qvel[1:] = (qpos[1:] - qpos[:-1]) * fps
    qvel[seq_start[:-1]] = 0.0
    err = np.linalg.norm(kin["fingertips"] - motion["fingertips"], axis=-1).mean(-1) * 1000.0
    seq_err = np.array([err[a:b].mean() for a, b in zip(seq_start[:-1], seq_start[1:])], np.float32)
    out = {"qpos": qpos, "qvel": qvel.astype(np.float32), "ctrl": qpos[:, actuator_joint_index(robot)],
           **kin, "error_mm": err.astype(np.float32), "seq_error_mm": seq_err, "fps": np.float64(fps)}
    for k in ("object_pos", "object_quat", "seq_start", "seq_object_ids", "seq_goal", "seq_split"):
        out[k] = motion[k]
    return out


def _sections(cfg) -> dict:
    c = to_dict(cfg)
    for k in ("source", "preprocess", "robot"):
        if k not in c:
            raise ConfigError(f"retarget config needs the '{k}' group (compose conf/retarget.yaml)")
    return c


def retargeted_artifact(cfg, *, force: bool | None = None, device: str | None = None) -> Artifact:
    """The cached ``retargeted.mcap`` for ``cfg`` ({source, preprocess, robot, ik, artifacts_dir}),
    built now (with stage 1 if needed) when absent or ``force``."""
    from data_pipeline import human_motion_artifact, schema
    from envs.robots import load_robot

    c = _sections(cfg)
    force = bool(c.get("force", False)) if force is None else force
    device = device or str(c.get("device", "cpu"))
    human = human_motion_artifact(c)
    ik = {**IK_DEFAULTS, **(c.get("ik") or {})}
    robot_cfg = c["robot"]
    key = cache_key(STAGE, ik, robot_cfg, human.digest, SCHEMA_VERSION)

    def make(path):
        started = time.time()
        robot = load_robot(robot_cfg)
        motion = human.arrays(schema.MOTION_ATTACHMENT)
        seqs = list(human.messages(schema.SEQUENCES_TOPIC))
        fps = float(seqs[0]["fps"]) if seqs else 20.0
        demos = retarget_motion(robot, motion, ik, fps, device)
        err = demos["error_mm"]
        summary = {"robot": robot.name, "frames": int(len(err)), "sequences": int(len(demos["seq_error_mm"])),
                   "error_mm": {"mean": float(err.mean()), "median": float(np.median(err)),
                                "p95": float(np.percentile(err, 95)), "max": float(err.max())},
                   "iterations": int(ik["iterations"]), "wall_s": time.time() - started}
        with ArtifactWriter(path, stage=STAGE, schema_version=SCHEMA_VERSION, key=key,
                            config={"ik": ik, "robot": robot_cfg, "human_motion": human.meta.key},
                            upstream={"human_motion": human.digest}) as w:
            w.attach_arrays(DEMOS, demos)
            w.attach("objects.npz", human.attachment(schema.OBJECTS_ATTACHMENT), "application/x-npz")
            for s, e in enumerate(demos["seq_error_mm"]):
                w.write("/sequences", {"index": s, "num_frames": int(demos["seq_start"][s + 1] - demos["seq_start"][s]),
                                       "error_mm": float(e)}, schema=SEQUENCE_SCHEMA)
            w.write("/summary", summary, schema=SUMMARY_SCHEMA)
        print(f"[trackrl] retargeted {summary['sequences']} sequences to {robot.name}: fingertip error "
              f"{summary['error_mm']['mean']:.1f} mm mean, {summary['error_mm']['p95']:.1f} mm p95")

    return cached(STAGE, key, artifacts_dir(c), make,
                  schema_version=SCHEMA_VERSION, force=force)


def summary(art: Artifact) -> dict:
    return next(iter(art.messages("/summary")))
