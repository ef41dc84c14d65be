"""Lift and Throw: lift the object and drop it into a bin standing on the table.

The bin (open box, mocap body ``bin``, inner half size ``bin_inner_half``, walls ``bin_height``) is
placed per episode uniformly in ``bin_low``..``bin_high`` (released code: bin at (0.37, 0, 0.10) in
its table frame; here on the table's +y side, inside the arm's reach from its base at x = -0.45).
Goal for the reward: bin centre + (0, 0, ``bin_height`` + ``goal_above``) (code: bin + 0.10 z).
Success: the object's COM inside the bin's inner box, below its rim and slower than ``rest_speed``
for ``hold_seconds`` (it rests inside). Failure: it leaves the table outside the bin; time-out.
The bin moves from episode to episode, so the policy observes its position (``bin_pos``: this
module's :func:`bin_position`, named in the yaml's ``observations.policy``).
"""

from __future__ import annotations

import torch

from envs.tasks import scene
from envs.tasks.base import OBJECT_TASK_KEYS, ObjectTask, sample_uniform
from trackrl_core.config_schema import F, Fs, Pos

KEYS = OBJECT_TASK_KEYS + (   # the rules of its yaml's keys (trackrl_core/config_schema.py)
    Fs("bin_inner_half", 0.0, length=2, lo_open=True), Pos("bin_height"),
    Fs("bin_low", length=2, at_most="bin_high"), Fs("bin_high", length=2), F("goal_above"), Pos("rest_speed"))


class LiftThrow(ObjectTask):
    num_objects = 1

    def build(self, spec) -> None:
        super().build(spec)
        scene.add_bin(spec, self.cfg["bin_inner_half"], float(self.cfg["bin_height"]))

    def bind(self, env) -> None:
        super().bind(env)
        self.mocap = int(env.mj_model.body_mocapid[env.mj_model.body("bin").id])
        self.bin_pos = torch.zeros(env.num_envs, 3, device=env.device)
        self.inner = torch.tensor(self.cfg["bin_inner_half"], device=env.device)
        self.bin_height = float(self.cfg["bin_height"])
        self.goal_offset = torch.tensor([0.0, 0.0, self.bin_height + float(self.cfg["goal_above"])],
                                        device=env.device)

    def reset(self, env, ids) -> None:
        super().reset(env, ids)
        xy = sample_uniform(env, self.cfg["bin_low"], self.cfg["bin_high"], (len(ids),))
        self.bin_pos[ids, :2] = xy
        env.mocap_pos[ids, self.mocap] = self.bin_pos[ids]

    def goal_for(self, env, ids, com):
        return self.bin_pos[ids] + self.goal_offset

    def in_bin(self) -> torch.Tensor:
        rel = self.target_pos - self.bin_pos
        speed = torch.linalg.norm(self.object_linvel[:, 0], dim=-1)
        return ((rel[:, 0].abs() < self.inner[0]) & (rel[:, 1].abs() < self.inner[1])
                & (rel[:, 2] < self.bin_height) & (speed < float(self.cfg["rest_speed"])))

    def update_state(self, env) -> None:
        super().update_state(env)
        self.near_goal = self.in_bin()



def off_table_outside_bin(env) -> torch.Tensor:
    """Termination term: the object left the table outside the bin (the bin stands on the table's edge)."""
    t = env.task
    return t.off_table() & ~t.in_bin() & ~t.success


def bin_position(env) -> torch.Tensor:
    """Policy observation term: the bin's centre [N, 3] (table frame, m), drawn anew each episode."""
    return env.task.bin_pos


def make_task(cfg: dict) -> LiftThrow:
    return LiftThrow(cfg)
