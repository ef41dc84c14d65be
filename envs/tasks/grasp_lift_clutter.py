"""Grasp and Lift - Clutter: three objects on the table; lift the one named by the goal label.

Slot 0 is the target (its DexYCB id is ``env.goal_label``, the label the predictor is conditioned
on); slots 1-2 are distractors. Objects are distinct per world when the configured list allows and
sit in distinct cells of a grid over the spawn range (no initial overlap). Success and failure as in
grasp_lift, on the target only: lifting a distractor earns nothing and does not count; any object
leaving the table fails the episode.
"""

from __future__ import annotations

from envs.tasks.base import GRID_SPAWN_KEYS, LIFT_TASK_KEYS, ObjectTask

KEYS = LIFT_TASK_KEYS + GRID_SPAWN_KEYS   # the rules of its yaml's keys (trackrl_core/config_schema.py)


class GraspLiftClutter(ObjectTask):
    num_objects = 3


def make_task(cfg: dict) -> GraspLiftClutter:
    return GraspLiftClutter(cfg)
