"""Reset curriculum: a fraction of episodes starts from a pre-grasp pose (an option, off in the
paper's presets).

A pre-grasp start puts the target object at the centre of the spawn area, turned to the yaw of its
scripted grasp (``conf/grasp_check/<robot>.yaml``, the grasps ``envs/grasp_check.py`` checks), the
arm where that grasp's descent ends (palm IK to the grasp's palm offset over the object's hull)
and the hand in the grasp's open pose: the hand is open around the object, and closing and lifting
are left to the policy. It shortens the exploration a from-home start needs before any lift or
success is seen, so the lift detection, hold counter, success bonus and success termination are
exercised by learning on a CPU; on a GPU it is a lever for a run that stalls before lifting.

Config (the task yaml's ``pregrasp``)::

    pregrasp:
      fraction: 0.0        # of episodes starting from a pre-grasp pose at first (0: off)
      anneal_success: 0.5  # the fraction falls linearly to 0 as the success rate of the episodes
                           # that started at home rises to this (null: no annealing)
      ema: 0.05            # weight of each step's ended episodes in that success rate's average

Logged: ``Curriculum/pregrasp_fraction`` and ``Episode/success_home`` (episodes that started at home).
"""

from __future__ import annotations

import numpy as np
import torch

from trackrl_core.config_schema import OPT, F
from trackrl_core.errors import ConfigError

# the rules of those keys, relative to ``task`` (a task's KEYS include them: envs/tasks/base.py); optional,
# as the curriculum is (a task yaml without ``pregrasp`` has none)
KEYS = (F("pregrasp.fraction", 0.0, 1.0, **OPT), F("pregrasp.anneal_success", 0.0, 1.0, null=True, **OPT),
        F("pregrasp.ema", 0.0, 1.0, **OPT))


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class PregraspStarts:
    def __init__(self, env, cfg: dict):
        from envs.robots import scripted
        from envs.robots.grasps import load_grasps

        task, robot = env.task, env.robot
        self.fraction0 = float(cfg["fraction"])
        self.anneal = None if cfg.get("anneal_success") is None else float(cfg["anneal_success"])
        self.ema_weight = float(cfg["ema"])
        if not 0.0 <= self.fraction0 <= 1.0:
            raise ConfigError(f"task.pregrasp.fraction={self.fraction0}: expected a fraction in [0, 1]")
        if not hasattr(task, "assets"):
            raise ConfigError(f"task.pregrasp: task={task.name} has no objects to grasp (grasp_lift, clutter, throw)")
        grasps = load_grasps(robot.name)
        missing = [a.name for a in task.assets if a.name not in grasps]
        if missing:
            raise ConfigError(f"task.pregrasp: conf/grasp_check/{robot.name}.yaml has no grasp for {missing}")
        centre = (np.asarray(task.cfg["spawn_low"], dtype=float) + np.asarray(task.cfg["spawn_high"], dtype=float)) / 2
        home_arm = np.array([robot.home_qpos[j] for j in robot.arm_joints])
        arm, hand_q, hand_ctrl, obj_qpos = [], [], [], []
        for a in task.assets:
            g = grasps[a.name]
            rot = _yaw_matrix(float(g["yaw"]))
            off = rot[:2, :2] @ a.box_pos[:2]
            pos = np.array([centre[0] - off[0], centre[1] - off[1], a.rest_z])
            hull = a.hull @ rot.T + pos
            top = np.array([(hull[:, 0].min() + hull[:, 0].max()) / 2, (hull[:, 1].min() + hull[:, 1].max()) / 2,
                            hull[:, 2].max()])
            at = top + np.asarray(g["palm_offset"], dtype=float)
            above = scripted.palm_ik(robot, at + [0, 0, 0.10], q_start=home_arm)
            arm.append(scripted.palm_ik(robot, at, q_start=above))
            hand_q.append([float(g["open"].get(j, robot.home_qpos.get(j, 0.0))) for j in robot.hand_joints])
            hand_ctrl.append(scripted.hand_targets(robot, g["open"], env.mj_model))
            yaw = float(g["yaw"])
            obj_qpos.append([*pos, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        t = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32, device=env.device)
        self.arm, self.hand_q, self.hand_ctrl, self.obj_qpos = t(arm), t(hand_q), t(hand_ctrl), t(obj_qpos)
        self.success_home = 0.0
        self.started = torch.zeros(env.num_envs, dtype=torch.bool, device=env.device)

    @property
    def fraction(self) -> float:
        if self.anneal is None:
            return self.fraction0
        return self.fraction0 * max(0.0, 1.0 - self.success_home / self.anneal)

    def apply(self, env, ids: torch.Tensor) -> None:
        """Turn a ``fraction`` of the worlds ``ids`` (reset, not yet kinematics) into pre-grasp starts."""
        pick = torch.rand(len(ids), generator=env.gen, device=env.device) < self.fraction
        self.started[ids] = pick
        ids = ids[pick]
        if len(ids) == 0:
            return
        task = env.task
        k = task.choice[ids, 0]
        a = task.qadr[0]
        env.qpos[ids, a:a + 7] = self.obj_qpos[k]
        q = env.qpos[ids]
        q[:, env.robot_qadr[: env.n_arm_joints]] = self.arm[k]
        q[:, env.robot_qadr[env.n_arm_joints:]] = self.hand_q[k]
        env.qpos[ids] = q
        ctrl = torch.cat([self.arm[k][:, : env.n_arm], self.hand_ctrl[k]], dim=-1)
        env.ctrl[ids[:, None], env.act_ids] = ctrl
        env.arm_target[ids] = ctrl[:, : env.n_arm]

    def episodes_ended(self, ids: torch.Tensor, success: torch.Tensor) -> dict[str, torch.Tensor]:
        """Update the home starts' success average from the episodes ``ids`` that ended; their log."""
        home = ~self.started[ids]
        log = {"Curriculum/pregrasp_fraction": torch.tensor(self.fraction, device=success.device)}
        if bool(home.any()):
            rate = success[ids][home].float().mean()
            self.success_home += self.ema_weight * (float(rate) - self.success_home)
            log["Episode/success_home"] = rate
        return log
