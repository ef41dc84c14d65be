"""Cabinet: grasp the drawer handle and pull the drawer open.

A fixed carcass with one drawer on a slide joint (travel ``travel`` = 0.4 m) and a bar handle
(:func:`envs.tasks.scene.add_cabinet`), facing the robot. Its "object" for the cloud and the critic
is the drawer: P points on the handle bar and the front panel (:func:`scene.handle_points`) moved by
the drawer's pose; ``target_pos`` is the handle centre (fingertip distances are to it).
``drawer_opening`` is the slide joint's position (m). Success: opening >= ``success_opening``
(0.32 m) for ``hold_seconds`` (10 control steps = 0.5 s). Failure: time-out only. No goal label
(label 0 = none).

The task's own terms (named in conf/task/cabinet.yaml): the critic's :func:`drawer_state`, the sparse
reward :func:`drawer_open`, and the dense reward's :func:`handle_grasp` and :class:`OpeningProgress`.
"""

from __future__ import annotations

import torch

from envs.observations import quat_rotate
from envs.rewards import PerWorldTerm
from envs.tasks import scene
from envs.tasks.base import TASK_KEYS, Task
from trackrl_core.config_schema import F, Fs, Pos

KEYS = TASK_KEYS + (   # the rules of its yaml's keys (trackrl_core/config_schema.py)
    Pos("success_opening"), Fs("cabinet.pos", length=2), F("cabinet.yaw"),
    *[Pos(f"cabinet.{k}") for k in ("width", "height", "depth", "drawer_height", "travel")])


class Cabinet(Task):
    num_objects = 1

    def __init__(self, cfg: dict):
        super().__init__(cfg)
        geo = {k: (tuple(v) if isinstance(v, list) else v) for k, v in cfg["cabinet"].items()}
        self.geometry = scene.CabinetGeometry(**geo)
        self.points = scene.handle_points(self.geometry, int(cfg["num_points"]), int(cfg["cloud_seed"]))

    def build(self, spec) -> None:
        scene.add_table(spec, self.cfg["table_half"])
        scene.add_cabinet(spec, self.geometry)

    def bind(self, env) -> None:
        super().bind(env)
        m = env.mj_model
        self.drawer = m.body("drawer").id
        self.handle = m.geom("drawer_handle").id
        j = m.joint("drawer_slide").id
        self.qadr, self.vadr = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
        # the drawer's opening direction in its own frame (on the device once: an upload per step syncs)
        self.slide_axis = torch.tensor([-1.0, 0.0, 0.0], device=env.device)
        pts = torch.as_tensor(self.points, device=env.device)
        self.cloud_local = pts[None, None].expand(env.num_envs, 1, -1, -1).contiguous()
        self.success_opening = float(self.cfg["success_opening"])
        self.drawer_opening = torch.zeros(env.num_envs, device=env.device)
        self.drawer_state = torch.zeros(env.num_envs, 2, device=env.device)   # opening (m), its velocity (m/s)

    def reset(self, env, ids) -> None:
        super().reset(env, ids)
        env.qpos[ids, self.qadr] = 0.0
        env.goal_label[ids] = 0

    def after_reset(self, env, ids) -> None:
        self.update_state(env)
        self.target_init_pos[ids] = self.target_pos[ids]
        # the goal: the handle at full travel along the slide axis
        axis = env.xmat[ids][:, self.drawer] @ self.slide_axis
        self.goal_pos[ids] = self.target_pos[ids] + self.geometry.travel * axis

    def update_state(self, env) -> None:
        self.object_pos = env.xipos[:, self.drawer][:, None]
        self.object_quat = env.xquat[:, self.drawer][:, None]
        v = env.qvel[:, self.vadr]
        axis = env.xmat[:, self.drawer] @ self.slide_axis
        self.object_linvel = (axis * v[:, None])[:, None]
        self.object_angvel = torch.zeros_like(self.object_linvel)
        self.drawer_opening = env.qpos[:, self.qadr]
        self.drawer_state = torch.stack([self.drawer_opening, v], -1)
        self.target_pos = env.geom_xpos[:, self.handle]
        self.goal_dist = torch.linalg.norm(self.target_pos - self.goal_pos, dim=-1)
        self.fingertip_dist = torch.linalg.norm(env.keypoints - self.target_pos[:, None], dim=-1)
        self.near_goal = self.drawer_opening >= self.success_opening
        origin, quat = env.xpos[:, self.drawer][:, None], env.xquat[:, self.drawer][:, None]
        env.object_clouds = quat_rotate(quat[:, :, None], self.cloud_local) + origin[:, :, None]

    def update(self, env) -> None:
        self.update_state(env)
        super().update(env)


def drawer_state(env) -> torch.Tensor:
    """Critic observation term: the drawer's opening (m) and its velocity (m/s), [N, 2]."""
    return env.task.drawer_state


def drawer_open(env, limit: float = 0.32, bonus: float = 1.0) -> torch.Tensor:
    """Reward term, the paper's cabinet task reward: x * (1 + bonus * [x >= limit]), x = drawer opening (m)."""
    x = env.task.drawer_opening
    return x * (1.0 + bonus * (x >= limit).float())


def handle_grasp(env, radius: float = 0.05) -> torch.Tensor:
    """Reward term: the fraction of the rewarded fingertips within ``radius`` of the handle."""
    close = (env.task.fingertip_dist < radius) & env.keypoint_rewarded
    return close.float().sum(-1) / env.keypoint_rewarded.float().sum()


class OpeningProgress(PerWorldTerm):
    """Reward term: improvement of the widest drawer opening so far (m)."""

    def current(self, env):
        return env.task.drawer_opening

    def __call__(self, env):
        x = self.current(env)
        r = (x - self.last).clamp(min=0.0)
        self.last = torch.maximum(self.last, x)
        return r


def make_task(cfg: dict) -> Cabinet:
    return Cabinet(cfg)
