"""Robots: xArm7 + Allegro / XHand / Schunk SVH built from primitives, keypoint maps, kinematics.

A robot is one module (``make_robot`` and ``KEYS``) + one yaml naming it, found by :mod:`envs.robots.registry`.

Public API: :class:`RobotSpec`, :class:`KeypointSlot` (``spec.py``), :func:`load_robot` and
:func:`known_robots` (``registry.py``), :class:`~envs.robots.kinematics.KeypointKinematics`
(``kinematics.py``), the scripted grasp (``scripted.py``), pictures (``render.py``).
"""

from envs.robots.registry import known_robots, load_robot
from envs.robots.spec import KeypointSlot, RobotSpec, action_to_ctrl

__all__ = ["KeypointSlot", "RobotSpec", "action_to_ctrl", "known_robots", "load_robot"]
