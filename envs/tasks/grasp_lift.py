"""Grasp and Lift: one YCB object at a random pose on the table; lift it to the goal height and hold it.

Goal: the object's COM at (spawn x, spawn y, ``goal_height``) (0.45 m, released code). Success: the
COM within ``success_tolerance`` of the goal for ``hold_seconds`` (paper 5 s, released code 2.5 s =
50 control steps; the yaml picks). Failure: the object leaves the table (``off_table``); time-out
after the episode length (30 s). ``lifted``: COM more than ``lift_height`` above its resting height
(the paper's ``obj_z > 0.1``, measured from rest so tall objects do not start "lifted").
"""

from __future__ import annotations

from envs.tasks.base import LIFT_TASK_KEYS, ObjectTask

KEYS = LIFT_TASK_KEYS   # the rules of its yaml's keys (trackrl_core/config_schema.py)


class GraspLift(ObjectTask):
    num_objects = 1


def make_task(cfg: dict) -> GraspLift:
    return GraspLift(cfg)
