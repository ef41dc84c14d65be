"""The one place that states trackrl's physics: timestep, solver, contact parameters, collision groups.

Robots (``envs/robots``) and task objects (``envs/tasks``) both take their contact parameters from
here, so a grasp behaves the same whatever builds the scene.

Timing. The released code runs IsaacGym at dt 1/120 s with 2 substeps (an effective physics step of
1/240 s) and acts every 6 sim steps (20 Hz). Here the physics step itself is :data:`TIMESTEP` = 1/240 s
and the policy acts every :data:`CONTROL_DECIMATION` = 12 physics steps (20 Hz). With the position
servos of the robots (arm kp up to 1500 on 0.1 armature, hand kp 40 on 0.01 armature) and the
``implicitfast`` integrator (servo damping integrated implicitly) this step is stable: measured in
``tests/test_robots_physics.py`` (random actions for 5 s, every robot, stays finite and in range;
the scripted grasp lifts its box). The same tests also pass at the released code's 1/120 s with 6
steps per action (what ``conf/sim/default.yaml`` runs), so either works; 1/240 s is the safer one
for stiff contacts (contact solref 0.01 s is below 2 dt at 1/120 s, where MuJoCo softens it).

Collision groups (MuJoCo's contype/conaffinity rule: two geoms touch if ``contype1 & conaffinity2``
or ``contype2 & conaffinity1``):

* world: table, objects, cabinet ...  contype 1, conaffinity 1 -> touch each other and robots;
* robot: arm and hand geoms           contype 2, conaffinity 1 -> touch the world, never each other.

Robot self-collision is off (as in the released IsaacGym code's hand assets, and much cheaper): finger
links cannot jam into each other, and arm links never collide with their neighbours' capsules.
"""

from __future__ import annotations

import mujoco

TIMESTEP = 1.0 / 240.0
CONTROL_DECIMATION = 12
CONTROL_DT = TIMESTEP * CONTROL_DECIMATION  # 0.05 s, 20 Hz

# Collision bits (see module docstring).
WORLD_CONTYPE, WORLD_CONAFFINITY = 1, 1
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1

# Contact parameters. solref (timeconst, dampratio): timeconst >= 2 * TIMESTEP keeps contacts stable;
# 0.01 s is stiff enough that a 5 cm box pressed by fingertips sinks < 1 mm. solimp: default-like
# impedance ramp over 1 mm. friction (sliding, torsional, rolling).
CONTACT_SOLREF = (0.01, 1.0)
CONTACT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
HAND_FRICTION = (1.5, 0.01, 0.0001)    # rubber-like finger pads
ARM_FRICTION = (0.8, 0.005, 0.0001)
OBJECT_FRICTION = (1.0, 0.005, 0.0001)
TABLE_FRICTION = (0.8, 0.005, 0.0001)
# condim 4 adds torsional friction: a pinched box does not spin about the contact normal.
HAND_CONDIM = 4
OBJECT_CONDIM = 4
DEFAULT_CONDIM = 3

# Joint-equality couplings (SVH): soft by default; FACTS §7 measured these to hold k*leader to 0.3 %.
COUPLING_SOLREF = (0.005, 1.0)
COUPLING_SOLIMP = (0.99, 0.999, 0.0001, 0.5, 2.0)

# Solver: Newton with few iterations is the mujoco-warp sweet spot for speed at this contact count.
SOLVER_ITERATIONS = 20
SOLVER_LS_ITERATIONS = 20


def apply_options(spec: mujoco.MjSpec, timestep: float = TIMESTEP) -> None:
    """Set the scene-wide simulation options (call once on the scene spec, robots and tasks alike)."""
    spec.compiler.degree = False  # every angle in trackrl is in radians
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
    spec.option.iterations = SOLVER_ITERATIONS
    spec.option.ls_iterations = SOLVER_LS_ITERATIONS
    spec.option.gravity = (0.0, 0.0, -9.81)


def set_contact(geom: mujoco.MjsGeom, kind: str) -> None:
    """Give a geom the collision group, friction and contact softness of its kind.

    ``kind``: "hand", "arm" (robot geoms), "object" (movable task objects), "world" (table, fixed
    furniture).
    """
    robot = kind in ("hand", "arm")
    geom.contype = ROBOT_CONTYPE if robot else WORLD_CONTYPE
    geom.conaffinity = ROBOT_CONAFFINITY if robot else WORLD_CONAFFINITY
    geom.friction = {"hand": HAND_FRICTION, "arm": ARM_FRICTION, "object": OBJECT_FRICTION,
                     "world": TABLE_FRICTION}[kind]
    geom.condim = {"hand": HAND_CONDIM, "object": OBJECT_CONDIM}.get(kind, DEFAULT_CONDIM)
    geom.solref = CONTACT_SOLREF
    geom.solimp = CONTACT_SOLIMP
    geom.priority = 1 if kind == "hand" else 0  # the hand's pad friction wins when mixing


def add_table(spec: mujoco.MjSpec, size=(0.5, 0.6, 0.02), pos=(0.0, 0.0)) -> mujoco.MjsGeom:
    """The canonical table: a box whose top face is the plane z = 0, workspace around the origin."""
    geom = spec.worldbody.add_geom(
        name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(size),
        pos=[pos[0], pos[1], -size[2]], rgba=[0.55, 0.45, 0.35, 1.0])
    set_contact(geom, "world")
    return geom


def add_floor_and_light(spec: mujoco.MjSpec) -> None:
    """Visual-only floor, a light and a skybox-free look for pictures (no collision: the table holds all)."""
    floor = spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1],
                                    pos=[0, 0, -0.75], rgba=[0.8, 0.8, 0.82, 1])
    floor.contype = 0
    floor.conaffinity = 0
    spec.worldbody.add_light(name="key_light", pos=[0.3, -0.5, 1.8], dir=[-0.1, 0.3, -1.0],
                             diffuse=[0.8, 0.8, 0.8])
