"""The one place that applies trackrl's physics: timestep, solver, contact parameters, collision groups.

The values live in ``conf/sim/default.yaml`` (the ``sim`` group TrackEnv composes); this module loads
that file as :data:`DEFAULT` and applies a :class:`Physics` to scene specs. Robots (``envs/robots``)
and task objects (``envs/tasks``) take their contact parameters from :func:`active`, so a scene
behaves the same whatever builds it. TrackEnv builds its scene inside ``using(Physics.from_cfg(
cfg.sim))``, so a Hydra override of ``sim.*`` reaches every geom; everything else (robot checks, the
scripted grasps, pictures) builds with :data:`DEFAULT`. ``docs/physics.md`` explains every value.

Collision groups (MuJoCo's contype/conaffinity rule: two geoms touch if ``contype1 & conaffinity2``
or ``contype2 & conaffinity1``):

* world: table, objects, cabinet ...  contype 1, conaffinity 1 -> touch each other and robots;
* robot: arm and hand geoms           contype 2, conaffinity 1 -> touch the world, never each other.

Robot self-collision is off (as in the released IsaacGym code's hand assets, and much cheaper): finger
links cannot jam into each other, and arm links never collide with their neighbours' capsules.
"""

from __future__ import annotations

import contextlib
import contextvars
from dataclasses import dataclass
from typing import Iterator

import mujoco
from omegaconf import OmegaConf

from trackrl_core.errors import ConfigError
from trackrl_core.stage import CONF_DIR, to_dict

SIM_CONFIG = CONF_DIR / "sim" / "default.yaml"
KINDS = ("hand", "arm", "object", "world")
ROBOT_KINDS = ("hand", "arm")

# Collision bits (see module docstring).
WORLD_CONTYPE, WORLD_CONAFFINITY = 1, 1
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1

_ENUMS = {"integrator": (mujoco.mjtIntegrator, "mjINT_"), "cone": (mujoco.mjtCone, "mjCONE_"),
          "solver": (mujoco.mjtSolver, "mjSOL_")}


def _enum(key: str, name: str, where: str = "sim"):
    """MuJoCo's enum value for option ``key`` named ``name`` (e.g. solver "newton")."""
    enum, prefix = _ENUMS[key]
    value = getattr(enum, prefix + name.upper(), None)
    if value is None:
        valid = [n[len(prefix):].lower() for n in enum.__members__]
        raise ConfigError(f"{where}.{key}={name!r} is not one of {valid}")
    return value


@dataclass(frozen=True)
class ContactKind:
    friction: tuple[float, float, float]   # sliding, torsional, rolling
    condim: int
    priority: int


@dataclass(frozen=True)
class Physics:
    dt: float
    decimation: int
    integrator: str
    cone: str
    solver: str
    iterations: int
    ls_iterations: int
    gravity: tuple[float, float, float]
    solref: tuple[float, float]
    solimp: tuple[float, ...]
    contact: dict[str, ContactKind]
    coupling_solref: tuple[float, float]
    coupling_solimp: tuple[float, ...]
    limit_solref: tuple[float, float]
    limit_solimp: tuple[float, ...]

    @property
    def control_dt(self) -> float:
        return self.dt * self.decimation

    @classmethod
    def from_cfg(cls, sim, where: str = "sim") -> "Physics":
        """From a ``sim`` config (dict or DictConfig); ConfigError naming the bad key."""
        sim = to_dict(sim)

        def get(key, convert, length=None):
            if key not in sim:
                raise ConfigError(f"{where}.{key} is missing (see {SIM_CONFIG})")
            try:
                value = convert(sim[key]) if length is None else tuple(float(v) for v in sim[key])
            except (TypeError, ValueError):
                raise ConfigError(f"{where}.{key}={sim[key]!r} is not valid") from None
            if length is not None and len(value) != length:
                raise ConfigError(f"{where}.{key} needs {length} numbers, got {sim[key]!r}")
            return value

        enums = {key: get(key, str).lower() for key in _ENUMS}
        for key, name in enums.items():
            _enum(key, name, where)
        dt, decimation = get("dt", float), get("decimation", int)
        if dt <= 0 or decimation < 1:
            raise ConfigError(f"{where}: dt must be > 0 and decimation >= 1, got {dt}, {decimation}")
        raw = get("contact", dict)
        missing = [k for k in KINDS if k not in raw]
        if missing:
            raise ConfigError(f"{where}.contact needs the kinds {list(KINDS)}; missing {missing}")
        contact = {k: Physics._kind(raw[k], f"{where}.contact.{k}") for k in KINDS}
        return cls(dt=dt, decimation=decimation, **enums, iterations=get("iterations", int),
                   ls_iterations=get("ls_iterations", int), gravity=get("gravity", None, 3),
                   solref=get("solref", None, 2), solimp=get("solimp", None, 5), contact=contact,
                   coupling_solref=get("coupling_solref", None, 2),
                   coupling_solimp=get("coupling_solimp", None, 5),
                   limit_solref=get("limit_solref", None, 2), limit_solimp=get("limit_solimp", None, 5))

    @staticmethod
    def _kind(raw, where: str) -> ContactKind:
        try:
            friction = tuple(float(v) for v in raw["friction"])
            kind = ContactKind(friction=friction, condim=int(raw["condim"]), priority=int(raw["priority"]))
        except (TypeError, ValueError, KeyError) as e:
            raise ConfigError(f"{where}: needs friction (3 numbers), condim and priority ({e})") from None
        if len(friction) != 3 or kind.condim not in (1, 3, 4, 6):
            raise ConfigError(f"{where}: friction needs 3 numbers and condim one of 1, 3, 4, 6; got {raw}")
        return kind


DEFAULT = Physics.from_cfg(OmegaConf.load(SIM_CONFIG), where=str(SIM_CONFIG))
# The defaults as plain numbers, for code that only needs the timing.
TIMESTEP = DEFAULT.dt
CONTROL_DECIMATION = DEFAULT.decimation
CONTROL_DT = DEFAULT.control_dt  # 0.05 s, 20 Hz

_ACTIVE: contextvars.ContextVar[Physics] = contextvars.ContextVar("trackrl_physics", default=DEFAULT)


def active() -> Physics:
    """The physics scenes are being built with now (:data:`DEFAULT` outside :func:`using`)."""
    return _ACTIVE.get()


@contextlib.contextmanager
def using(params: Physics) -> Iterator[Physics]:
    """Build scenes with ``params`` inside the block (TrackEnv: its composed ``sim`` config)."""
    token = _ACTIVE.set(params)
    try:
        yield params
    finally:
        _ACTIVE.reset(token)


def apply_options(spec: mujoco.MjSpec, timestep: float | None = None) -> None:
    """Set the scene-wide simulation options (call once on the scene spec, robots and tasks alike)."""
    p = active()
    spec.compiler.degree = False  # every angle in trackrl is in radians
    spec.option.timestep = p.dt if timestep is None else timestep
    spec.option.integrator = _enum("integrator", p.integrator)
    spec.option.cone = _enum("cone", p.cone)
    spec.option.solver = _enum("solver", p.solver)
    spec.option.iterations = p.iterations
    spec.option.ls_iterations = p.ls_iterations
    spec.option.gravity = p.gravity


def set_contact(geom: mujoco.MjsGeom, kind: str) -> None:
    """Give a geom the collision group, friction and contact softness of its kind.

    ``kind``: "hand", "arm" (robot geoms), "object" (movable task objects), "world" (table, fixed
    furniture).
    """
    p = active()
    robot = kind in ROBOT_KINDS
    geom.contype = ROBOT_CONTYPE if robot else WORLD_CONTYPE
    geom.conaffinity = ROBOT_CONAFFINITY if robot else WORLD_CONAFFINITY
    c = p.contact[kind]
    geom.friction = c.friction
    geom.condim = c.condim
    geom.priority = c.priority
    geom.solref = p.solref
    geom.solimp = p.solimp


def set_coupling(eq: mujoco.MjsEquality) -> None:
    """Stiff solver parameters for a joint-equality coupling (SVH follower = k * leader)."""
    p = active()
    eq.solref = p.coupling_solref
    eq.solimp = p.coupling_solimp


def set_limit(joint: mujoco.MjsJoint) -> None:
    """Solver parameters of a joint's range limit (as stiff as contacts: limits are hard stops)."""
    p = active()
    joint.solref_limit = p.limit_solref
    joint.solimp_limit = p.limit_solimp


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
