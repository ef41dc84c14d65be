"""Grasp check: can a hand pick up a task object in the env's own physics? (a test/benchmark helper)

Not part of any policy. For one robot x grasp_lift object x mass/friction *corner* the check builds a
one-world :class:`envs.env.TrackEnv` (the env's scene, options, object hull and domain randomisation;
the corner pins ``task.randomize.mass_scale``/``friction_scale`` to one end of each range) and drives
it through the env's own action interface with a scripted open-loop grasp:

    settle -> move over the object -> descend -> close the hand -> lift by LIFT -> hold HOLD seconds

Arm targets come from palm IK (:func:`envs.robots.scripted.palm_ik`, palm down, fingers along +x)
to points given relative to the object's world bounding box at spawn; hand targets from an open and
a closed joint pose. A grasp is a dict::

    {yaw: object yaw at spawn (rad), palm_offset: (dx, dy, dz) palm centre relative to the top centre
     of the object's bounding box, open: {joint: angle}, close: {joint: angle}}

Result per run: ``lift`` (COM rise at the end of the lift, m), ``held`` (COM stayed >= ``lift_height``
(task yaml, 0.10 m) above rest for the whole hold), ``slip`` (how far the COM moved in the palm frame
during the hold, m). :class:`ClassicTwin` replays the same world on classic MuJoCo (the grasp search
objective: fast, CPU); the check itself runs on mujoco-warp. Grasps live in
``conf/grasp_check/<robot>.yaml``; ``benchmarks/grasp_check.py`` prints the table and searches.
"""

from __future__ import annotations

import copy
import importlib
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from envs.env import PER_WORLD_FIELDS, TrackEnv, make_env
from envs.robots import scripted
from envs.robots.grasps import load_grasps
from envs.robots.spec import RobotSpec
from trackrl_core.errors import ConfigError
from trackrl_core.stage import to_dict

LIFT = 0.20     # m the palm rises after closing (COM ends < the 0.35 m where grasp_lift's goal begins)
HOLD = 2.0      # s held at the top (the 2 s)
# Phase end times (s): settle, move over, descend, close, lift, then the hold.
PHASES = (("settle", 0.3), ("over", 1.5), ("descend", 2.3), ("close", 3.1), ("lift", 4.5))
CORNERS = ("light_grippy", "heavy_slippery")  # (mass low, friction high), (mass high, friction low)


@dataclass
class GraspResult:
    robot: str
    obj: str
    corner: str
    lift: float          # COM rise at the end of the lift phase (m)
    hold_min: float      # lowest COM rise during the hold (m)
    slip: float          # COM displacement in the palm frame over the hold (m)
    mass: float          # the object's mass in this world (kg)
    friction: float      # its sliding friction in this world
    lift_height: float   # the task's "lifted" height (m)
    coupling_error: float  # worst |follower - k * leader| once closed (rad; 0 without couplings)
    finite: bool

    @property
    def lifted(self) -> bool:
        return self.finite and self.lift >= self.lift_height

    @property
    def held(self) -> bool:
        return self.finite and self.hold_min >= self.lift_height


def corner_overrides(task_cfg: dict, corner: str) -> list[str]:
    """Hydra overrides pinning the task's mass and friction randomisation to one corner."""
    if corner not in CORNERS:
        raise ConfigError(f"grasp check: corner {corner!r} is not one of {CORNERS}")
    m_lo, m_hi = task_cfg["randomize"]["mass_scale"]
    f_lo, f_hi = task_cfg["randomize"]["friction_scale"]
    m, f = (m_lo, f_hi) if corner == "light_grippy" else (m_hi, f_lo)
    return [f"task.randomize.mass_scale=[{m},{m}]", f"task.randomize.friction_scale=[{f},{f}]"]


PLAN_ARM_SPEED = 2.0   # rad/s at a = 1 while the scripted grasp drives the arm


def check_env(robot: str, obj: str, corner: str, yaw: float, overrides=()) -> TrackEnv:
    """One world of grasp_lift holding ``obj`` at the origin, yaw ``yaw``, the arm exactly at home."""
    from trackrl_core.stage import compose

    task = to_dict(compose("env", ["task=grasp_lift"]))["task"]
    if obj not in task["objects"]:
        raise ConfigError(f"grasp check: {obj!r} is not a grasp_lift object; they are {task['objects']}")
    return make_env([f"robot={robot}", "task=grasp_lift", "num_envs=1", "reward=task",
                     f"task.objects=[{obj}]", "task.spawn_low=[0,0]", "task.spawn_high=[0,0]",
                     f"task.yaw_range=[{yaw},{yaw}]", "task.randomize.arm_noise=0",
                     # the plans' arm timing (keyframes found at 2 rad/s); the policy's slower
                     # arm_speed is an exploration choice, not a physical limit of the grasp
                     f"robot.arm_speed={PLAN_ARM_SPEED}",
                     *corner_overrides(task, corner), *overrides])


def object_box(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """World-axis bounding box (low, high) of the target object's collision hull."""
    g = model.geom("object_0_geom").id
    mesh = model.geom_dataid[g]
    adr, n = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
    v = model.mesh_vert[adr:adr + n] @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
    return v.min(0), v.max(0)


def plan(robot, grasp: dict, model: mujoco.MjModel, box) -> list:
    """Keyframes (time, arm targets, hand targets) of the scripted grasp over bounding box ``box``."""
    low, high = box
    top = np.array([(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, high[2]])
    at = top + np.asarray(grasp["palm_offset"], dtype=float)
    home_arm = np.array([robot.home_qpos[j] for j in robot.arm_joints])
    q_above = scripted.palm_ik(robot, at + [0, 0, 0.10], q_start=home_arm)
    q_at = scripted.palm_ik(robot, at, q_start=q_above)
    q_up = scripted.palm_ik(robot, at + [0, 0, LIFT], q_start=q_at)
    h_home = scripted.hand_targets(robot, robot.home_qpos, model)
    h_open = scripted.hand_targets(robot, grasp["open"], model)
    h_close = scripted.hand_targets(robot, grasp["close"], model)
    t = dict(PHASES)
    return [(0.0, home_arm, h_home), (t["settle"], home_arm, h_home), (t["over"], q_above, h_open),
            (t["descend"], q_at, h_open), (t["close"], q_at, h_close), (t["lift"], q_up, h_close)]


def scripted_action(keys, time: float, arm_target: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor,
                    arm_speed: float, control_dt: float) -> torch.Tensor:
    """Env actions [N, A] whose servo targets follow the plan at ``time``: arm deltas from the
    current ``arm_target`` ([na] or [N, na]; clipped to the arm speed), absolute hand targets."""
    tgt = torch.tensor(scripted._interp(keys, time), dtype=torch.float32)
    na = arm_target.shape[-1]
    a_arm = ((tgt[:na] - arm_target) / (arm_speed * control_dt)).reshape(-1, na)
    a_hand = 2 * (tgt[na:] - lo[na:]) / (hi[na:] - lo[na:]) - 1
    return torch.cat([a_arm, a_hand.expand(a_arm.shape[0], -1)], -1).clamp(-1, 1)


class WarpWorld:
    """World 0 of ``env`` itself (mujoco-warp): what the check runs."""

    def __init__(self, env: TrackEnv):
        self.env, self.model = env, env.mj_model
        self.data = mujoco.MjData(self.model)  # host copy of the reset state, for the object's box
        self.data.qpos[:] = env.qpos[0].cpu().numpy()
        mujoco.mj_kinematics(self.model, self.data)

    @property
    def arm_target(self) -> torch.Tensor:
        return self.env.arm_target[0].cpu()

    def step(self, action: torch.Tensor) -> None:
        self.env.step(action.to(self.env.device))

    def state(self):
        """(object COM, palm position, palm rotation, qpos) of the world."""
        e, b, p = self.env, self.env.task.body_ids[0].item(), self.env.palm_id
        f = lambda x: x.cpu().numpy().astype(np.float64)
        return f(e.xipos[0, b]), f(e.xpos[0, p]), f(e.xmat[0, p]).reshape(3, 3), f(e.qpos[0])


class ClassicTwin:
    """World 0 of ``env`` on classic MuJoCo: the same model, per-world constants, reset state and
    control mapping, stepped with ``mj_step`` (the search objective; mujoco-warp remains the check)."""

    def __init__(self, env: TrackEnv):
        self.env, self.robot = env, env.robot
        self.model = m = copy.deepcopy(env.mj_model)
        for f in PER_WORLD_FIELDS:
            getattr(m, f)[...] = env.model_view(f)[0].cpu().numpy().reshape(getattr(m, f).shape)
        self.data = mujoco.MjData(m)
        self.qpos0 = env.qpos[0].cpu().numpy().astype(np.float64)
        self.ctrl0 = env.ctrl[0].cpu().numpy().astype(np.float64)
        self.act_ids = env.act_ids.cpu().numpy()
        self.body, self.palm = env.task.body_ids[0].item(), env.palm_id
        self.reset()

    def reset(self, yaw: float | None = None) -> None:
        """Back to the env's reset state; ``yaw``: turn the object about z first (search only)."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self.qpos0
        if yaw is not None:
            a = self.env.task.qadr[0]
            self.data.qpos[a + 3:a + 7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        self.data.ctrl[:] = self.ctrl0
        self.arm_target = self.env.arm_target[0].cpu().clone()
        mujoco.mj_forward(self.model, self.data)

    def step(self, action: torch.Tensor) -> None:
        ctrl = self.robot.action_to_ctrl(action[0], self.arm_target, dt=self.env.control_dt)
        self.arm_target = ctrl[: self.env.n_arm]
        self.data.ctrl[self.act_ids] = ctrl.numpy()
        for _ in range(self.env.decimation):
            mujoco.mj_step(self.model, self.data)

    def state(self):
        d = self.data
        return (d.xipos[self.body].copy(), d.xpos[self.palm].copy(), d.xmat[self.palm].reshape(3, 3).copy(),
                d.qpos.copy())


def run_grasp(env: TrackEnv, grasp: dict, world: WarpWorld | ClassicTwin | None = None,
              give_up: float | None = None) -> dict:
    """Run ``grasp`` on ``world`` (default: the env's world 0 on mujoco-warp, fresh from its reset;
    a ClassicTwin must be reset by the caller). ``give_up``: stop after the lift phase if the COM rose
    less than this (search speed). Returns lift, hold_min, slip (m), coupling_error (rad), the COM
    trace and whether it stayed finite / ran to the end."""
    world = world or WarpWorld(env)
    keys = plan(env.robot, grasp, world.model, object_box(world.model, world.data))
    rest = world.state()[0]
    t = dict(PHASES)
    n_steps = int(round((t["lift"] + HOLD) / env.control_dt))
    lift_step = int(round(t["lift"] / env.control_dt)) - 1
    closed_step = int(round(t["close"] / env.control_dt)) - 1
    lo, hi = env.ctrl_low.cpu(), env.ctrl_high.cpu()
    trace, rel, qpos = [], [], []
    for i in range(n_steps):
        world.step(scripted_action(keys, (i + 1) * env.control_dt, world.arm_target, lo, hi,
                                   env.robot.arm_speed, env.control_dt))
        com, palm, rot, q = world.state()
        trace.append(com)
        rel.append(rot.T @ (com - palm))
        qpos.append(q)
        if i == lift_step and give_up is not None and com[2] - rest[2] < give_up:
            break
    trace, qpos = np.array(trace), np.array(qpos)
    rise = trace[:, 2] - rest[2]
    adr = lambda j: env.mj_model.joint(j).qposadr[0]
    closed = qpos[closed_step:]
    coupling = max((np.abs(closed[:, adr(f)] - k * closed[:, adr(ld)]).max()
                    for f, ld, k in env.robot.couplings), default=0.0)
    complete = len(trace) == n_steps
    return {"lift": float(rise[min(lift_step, len(rise) - 1)]), "hold_min": float(rise[lift_step:].min()),
            "slip": float(np.linalg.norm(rel[-1] - rel[lift_step])) if complete else np.inf,
            "coupling_error": float(coupling), "complete": complete,
            "finite": bool(np.isfinite(trace).all()), "trace": trace}


def check(robot: str, obj: str, corner: str, grasp: dict | None = None, overrides=()) -> GraspResult:
    """The grasp check for one robot x object x corner, on mujoco-warp through the env (``grasp``:
    default the stored one; ``overrides``: more Hydra overrides, e.g. ``robot.hand_gains.torque=0.35``)."""
    if grasp is None:
        grasps = load_grasps(robot)
        if obj not in grasps:
            raise ConfigError(f"grasp check: conf/grasp_check/{robot}.yaml has no grasp for {obj!r}; "
                              f"it has {sorted(grasps)}")
        grasp = grasps[obj]
    env = check_env(robot, obj, corner, float(grasp["yaw"]), overrides)
    b, g = env.task.body_ids[0].item(), env.task.geom_ids[0]
    r = run_grasp(env, grasp)
    return GraspResult(robot, obj, corner, r["lift"], r["hold_min"], r["slip"],
                       mass=float(env.model_view("body_mass")[0, b]),
                       friction=float(env.model_view("geom_friction")[0, g, 0]),
                       lift_height=float(env.task.lift_height), coupling_error=r["coupling_error"],
                       finite=r["finite"])


# ----------------------------------------------------------------- finding the grasps (search)
# A grasp must hold in both corners and with the palm 5 mm off in x or y (robustness: what is found
# on classic MuJoCo must transfer to mujoco-warp, and stored values are rounded).
JITTER = ((0.0, 0.0), (0.005, 0.0), (-0.005, 0.0), (0.0, 0.005), (0.0, -0.005))


def _rounded(grasp: dict) -> dict:
    r = lambda v: round(float(v), 3)
    return {"yaw": r(grasp["yaw"]), "palm_offset": [r(v) for v in grasp["palm_offset"]],
            "open": {j: r(v) for j, v in grasp["open"].items()},
            "close": {j: r(v) for j, v in grasp["close"].items()}}


def sample_grasp(robot: RobotSpec, rng: np.random.Generator) -> dict:
    """A random grasp: object yaw, palm offset over the object's top, the robot module's hand poses
    (``sample_grasp`` in its module, e.g. ``envs/robots/allegro.py``); rounded to 1 mrad / 1 mm like the yaml."""
    hand = importlib.import_module(robot.module).sample_grasp(rng)
    u = lambda lo, hi: float(rng.uniform(lo, hi))
    # palm x back to 16 cm: the SVH's and XHand's palm body sits at the wrist, 11 cm behind the knuckles
    return _rounded({"yaw": u(0.0, np.pi), "palm_offset": [u(-0.16, 0.0), u(-0.03, 0.04), u(-0.02, 0.10)],
                     "open": hand["open"], "close": hand["close"]})


def perturb(grasp: dict, rng: np.random.Generator, scale: float) -> dict:
    """A Gaussian neighbour of ``grasp`` (yaw 0.2 rad, offsets 1 cm, joints 0.15 rad, times ``scale``)."""
    n = lambda v, s: float(v + rng.normal(0.0, s * scale))
    return _rounded({"yaw": n(grasp["yaw"], 0.2), "palm_offset": [n(v, 0.01) for v in grasp["palm_offset"]],
                     "open": {j: n(v, 0.15) for j, v in grasp["open"].items()},
                     "close": {j: n(v, 0.15) for j, v in grasp["close"].items()}})


def grasp_score(envs, twins, grasp: dict) -> float:
    """Worst over corners x palm jitters of (lowest hold lift, capped at 0.15 m) - slip, on classic
    MuJoCo; a grasp that drops the object scores its lift - 1."""
    worst = np.inf
    for dx, dy in JITTER:
        g = dict(grasp, palm_offset=[grasp["palm_offset"][0] + dx, grasp["palm_offset"][1] + dy,
                                     grasp["palm_offset"][2]])
        for env, twin in zip(envs, twins):
            twin.reset(g["yaw"])
            r = run_grasp(env, g, twin, give_up=0.05)
            s = min(r["hold_min"], 0.15) - r["slip"] if r["complete"] and r["finite"] else r["lift"] - 1.0
            worst = min(worst, s)
            if worst < 0.0:  # dropped once: the other conditions cannot raise the minimum
                return float(worst)
    return float(worst)


def search(robot: str, obj: str, samples: int, refine: int, seed: int = 0, start: dict | None = None,
           log=None) -> tuple[float, dict]:
    """Random search (``samples``), then ``refine`` Gaussian refinements of the best, on classic
    MuJoCo (:func:`grasp_score`): how the grasps in ``conf/grasp_check/`` were found. ``start``: a
    grasp to refine from (e.g. the stored one)."""
    if samples < 1 and not start:
        raise ConfigError("grasp search: refining needs a start grasp or at least one random sample")
    envs = [check_env(robot, obj, c, 0.0) for c in CORNERS]
    twins = [ClassicTwin(e) for e in envs]
    rng = np.random.default_rng(seed)
    start = _rounded(start) if start else None
    best = (grasp_score(envs, twins, start), start) if start else (-np.inf, None)
    for i in range(samples):
        g = sample_grasp(envs[0].robot, rng)
        s = grasp_score(envs, twins, g)
        if s > best[0]:
            best = (s, g)
            if log:
                log(f"  sample {i}: {s:.3f}")
    for i in range(refine):
        g = perturb(best[1], rng, 1.0 if i < refine // 2 else 0.4)
        s = grasp_score(envs, twins, g)
        if s > best[0]:
            best = (s, g)
            if log:
                log(f"  refine {i}: {s:.3f}")
    return best
