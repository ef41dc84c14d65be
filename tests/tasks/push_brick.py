"""A test-only task, one module plus one yaml (``tests/conf/task/push_brick.yaml``), touching no shared
file: push the foam brick across the table to a goal drawn anew each episode, without lifting it.

It brings its own policy observation (:func:`goal_position`: the goal moves, so the policy must see
it), its own termination (:func:`lifted_off`: a push task fails when the brick is lifted), its own
reward term (:func:`goal_closeness`) and its own keys' rules (``KEYS``: the goal's offset range); the
rest is the shared object-task logic.
"""

from __future__ import annotations

import torch

from envs.tasks.base import OBJECT_TASK_KEYS, ObjectTask, sample_uniform
from trackrl_core.config_schema import Fs

KEYS = OBJECT_TASK_KEYS + (Fs("goal_offset_low", length=2, at_most="goal_offset_high"), Fs("goal_offset_high", length=2))


class PushBrick(ObjectTask):
    num_objects = 1

    def goal_for(self, env, ids, com):
        goal = com.clone()
        goal[:, :2] += sample_uniform(env, self.cfg["goal_offset_low"], self.cfg["goal_offset_high"],
                                      (len(ids),))
        return goal


def goal_position(env) -> torch.Tensor:
    """Policy observation term: where the brick must go [N, 3] (table frame, m)."""
    return env.task.goal_pos


def lifted_off(env) -> torch.Tensor:
    """Termination term: the brick was lifted (this task pushes) before success."""
    return env.task.lifted & ~env.task.success


def goal_closeness(env) -> torch.Tensor:
    """Reward term: minus the brick's distance to its goal (m)."""
    return -env.task.goal_dist


def make_task(cfg: dict) -> PushBrick:
    return PushBrick(cfg)
