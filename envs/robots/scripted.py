"""Scripted open-loop grasp: a physical check that a robot model can pick up a box.

The palm (facing down, fingers along +x) moves over a box on the table, descends, the hand closes
from its ``GRASP["open"]`` to its ``GRASP["close"]`` pose (per-hand constants in the robot module,
handed to its RobotSpec as ``box_grasp``),
the arm lifts by ``LIFT`` and holds. Arm servo targets come from damped-least-squares IK on the
classic MuJoCo model, planned once; the physics is mujoco-warp. ``run_grasp`` reports the box lift
and, for coupled hands, the worst follower-vs-k*leader error during the grasp.
"""

from __future__ import annotations

import importlib

import mujoco
import numpy as np

from envs import physics
from envs.robots.spec import RobotSpec
from envs.robots.warpsim import WarpSim

# Palm frame columns in the world: hand x (palm back) up, fingers (hand z) along +x.
PALM_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]]).T
BOX_HALF = 0.0275         # 5.5 cm cube
BOX_MASS = 0.1
LIFT = 0.20
# Phase end times (s): settle, move over, descend, close, lift, hold.
PHASES = (("settle", 0.3), ("over", 1.3), ("descend", 2.0), ("close", 2.8), ("lift", 4.0),
          ("hold", 6.0))


def palm_ik(robot: RobotSpec, target_pos, target_rot=PALM_DOWN, q_start=None, iters=200,
            model: mujoco.MjModel | None = None) -> np.ndarray:
    """Arm angles (7,) putting ``robot.palm_body`` at ``target_pos`` with orientation ``target_rot``."""
    m = model or robot.model
    d = mujoco.MjData(m)
    adr = np.array([m.joint(j).qposadr[0] for j in robot.arm_joints])
    dof = np.array([m.joint(j).dofadr[0] for j in robot.arm_joints])
    lo, hi = m.jnt_range[[m.joint(j).id for j in robot.arm_joints]].T
    d.qpos[adr] = q_start if q_start is not None else [robot.home_qpos[j] for j in robot.arm_joints]
    palm = m.body(robot.palm_body).id
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for _ in range(iters):
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        rot = d.xmat[palm].reshape(3, 3)
        err = np.concatenate([np.asarray(target_pos) - d.xpos[palm],
                              0.5 * sum(np.cross(rot[:, i], target_rot[:, i]) for i in range(3))])
        if np.linalg.norm(err) < 1e-7:
            break
        mujoco.mj_jacBody(m, d, jp, jr, palm)
        jac = np.vstack([jp, jr])[:, dof]
        d.qpos[adr] = np.clip(d.qpos[adr] + jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), err),
                              lo, hi)
    return d.qpos[adr].copy()


def grasp_scene(robot: RobotSpec, box_pos=(0.0, 0.0), timestep: float = physics.TIMESTEP) -> mujoco.MjSpec:
    """Table + robot + a free 5.5 cm box (body ``box``) resting on the table at ``box_pos``."""
    scene = mujoco.MjSpec()
    physics.apply_options(scene, timestep)
    physics.add_table(scene)
    robot.attach_to(scene)
    body = scene.worldbody.add_body(name="box", pos=[box_pos[0], box_pos[1], BOX_HALF])
    body.add_freejoint(name="box_free")
    geom = body.add_geom(name="box_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[BOX_HALF] * 3,
                         rgba=[0.2, 0.6, 0.9, 1])
    geom.mass = BOX_MASS
    physics.set_contact(geom, "object")
    return scene


def hand_targets(robot: RobotSpec, pose: dict[str, float], model: mujoco.MjModel) -> np.ndarray:
    """Hand actuator targets for a joint-name -> angle pose (missing joints: 0, clipped to range)."""
    out = []
    for name in robot.hand_actuators:
        act = model.actuator(name)
        joint = model.joint(act.trnid[0]).name
        out.append(np.clip(pose.get(joint, 0.0), *act.ctrlrange))
    return np.array(out)


def plan(robot: RobotSpec, grasp: dict, model: mujoco.MjModel, box_xy=(0.0, 0.0)):
    """Keyframes (time, arm targets, hand targets) of the scripted grasp."""
    off = np.asarray(grasp["palm_offset"])
    box = np.array([box_xy[0], box_xy[1], BOX_HALF])
    home_arm = np.array([robot.home_qpos[j] for j in robot.arm_joints])
    above = palm_ik(robot, box + off + [0, 0, 0.10], q_start=home_arm)
    at = palm_ik(robot, box + off, q_start=above)
    up = palm_ik(robot, box + off + [0, 0, LIFT], q_start=at)
    h_home = hand_targets(robot, robot.home_qpos, model)
    h_open = hand_targets(robot, grasp["open"], model)
    h_close = hand_targets(robot, grasp["close"], model)
    t = dict(PHASES)
    return [(0.0, home_arm, h_home), (t["settle"], home_arm, h_home), (t["over"], above, h_open),
            (t["descend"], at, h_open), (t["close"], at, h_close), (t["lift"], up, h_close),
            (t["hold"], up, h_close)]


def _interp(keys, time: float):
    for (t0, a0, h0), (t1, a1, h1) in zip(keys, keys[1:]):
        if time <= t1:
            w = 0.0 if t1 == t0 else (time - t0) / (t1 - t0)
            return np.concatenate([a0 + w * (a1 - a0), h0 + w * (h1 - h0)])
    return np.concatenate([keys[-1][1], keys[-1][2]])


def home_qpos0(robot: RobotSpec, model: mujoco.MjModel) -> np.ndarray:
    """The model's ``qpos0`` with the robot's joints at its home configuration."""
    qpos0 = model.qpos0.copy()
    for joint, value in robot.home_qpos.items():
        qpos0[model.joint(joint).qposadr[0]] = value
    return qpos0


def actuator_ids(robot: RobotSpec, model: mujoco.MjModel) -> np.ndarray:
    """Model actuator indices of the robot's actuators, in the action order (arm, then hand)."""
    return np.array([model.actuator(n).id for n in robot.actuators])


def run_grasp(robot: RobotSpec, nworld: int = 1, device: str = "cpu", box_xy=(0.0, 0.0),
              grasp: dict | None = None, timestep: float = physics.TIMESTEP) -> dict:
    """Run the scripted grasp on mujoco-warp; returns lift/hold numbers and a recorded trajectory
    (one sample per 20 Hz control step)."""
    grasp = grasp or robot.box_grasp
    if grasp is None:
        from trackrl_core.errors import ConfigError
        raise ConfigError(f"robot {robot.name!r} has no scripted box grasp (its module passes none)")
    record_every = int(round(physics.CONTROL_DT / timestep))
    model = grasp_scene(robot, box_xy, timestep).compile()
    keys = plan(robot, grasp, model, box_xy)
    qpos0 = home_qpos0(robot, model)
    act_ids = actuator_ids(robot, model)
    ctrl = np.zeros(model.nu)
    ctrl[act_ids] = _interp(keys, 0.0)
    sim = WarpSim(model, nworld, steps_per_call=record_every, device=device, qpos0=qpos0,
                  ctrl0=ctrl, nconmax=96, njmax=384)
    box_body = model.body("box").id
    n_calls = int(round(PHASES[-1][1] / (timestep * record_every)))
    times, box_z, qpos = [], [], []
    for i in range(n_calls):
        time = i * record_every * timestep
        ctrl[act_ids] = _interp(keys, time)
        sim.set_ctrl(ctrl)
        sim.step()
        times.append(time + record_every * timestep)
        box_z.append(sim.xpos[:, box_body, 2])
        qpos.append(sim.qpos)
    times, box_z, qpos = np.array(times), np.array(box_z), np.array(qpos)
    t = dict(PHASES)
    hold = times >= t["lift"]
    result = {"times": times, "box_z": box_z, "qpos": qpos, "model": model,
              "lift": box_z[-1] - BOX_HALF, "hold_min_lift": box_z[hold].min(axis=0) - BOX_HALF,
              "hold_seconds": t["hold"] - t["lift"]}
    grasping = times >= t["close"]
    errs = [np.abs(qpos[grasping][..., model.joint(f).qposadr[0]]
                   - k * qpos[grasping][..., model.joint(ld).qposadr[0]]).max()
            for f, ld, k in robot.couplings]
    result["coupling_error"] = max(errs) if errs else 0.0
    return result


# ------------------------------------------------------------------ finding a hand's GRASP constants
def classic_lift(robot: RobotSpec, grasp: dict, box_xy=(0.0, 0.0), model=None) -> float:
    """Lowest box lift during the hold, on classic MuJoCo (fast, CPU): the search objective."""
    model = model or grasp_scene(robot, box_xy).compile()
    data = mujoco.MjData(model)
    keys = plan(robot, grasp, model, box_xy)
    data.qpos[:] = home_qpos0(robot, model)
    act_ids = actuator_ids(robot, model)
    box, t = model.body("box").id, dict(PHASES)
    lowest = np.inf
    for i in range(int(t["hold"] / model.opt.timestep)):
        time = i * model.opt.timestep
        data.ctrl[act_ids] = _interp(keys, time)
        mujoco.mj_step(model, data)
        if time >= t["lift"]:
            lowest = min(lowest, data.xpos[box][2])
    return float(lowest - BOX_HALF)


def search_grasp(robot: RobotSpec, samples: int, seed: int = 0,
                 offsets=((0, 0), (0.01, 0), (-0.01, 0), (0, 0.01), (0, -0.01))) -> tuple[float, dict]:
    """Random search over the robot module's ``sample_grasp(rng)`` for the grasp whose worst lift
    over box positions ``offsets`` is highest. How each module's GRASP constant was found."""
    sample = importlib.import_module(robot.module).sample_grasp
    models = {o: grasp_scene(robot, o).compile() for o in offsets}
    rng = np.random.default_rng(seed)
    best = (-np.inf, None)
    for _ in range(samples):
        grasp = sample(rng)
        worst = np.inf
        for o in offsets:  # stop at the first failing position: most samples fail at once
            worst = min(worst, classic_lift(robot, grasp, o, models[o]))
            if worst < 0.10:
                break
        if worst > best[0]:
            best = (worst, grasp)
    return best


if __name__ == "__main__":
    import argparse
    import json

    from envs.robots.registry import load_robot, robot_config

    parser = argparse.ArgumentParser(description="Run the scripted grasp, or search for GRASP constants")
    parser.add_argument("--robot", default="allegro")
    parser.add_argument("--override", nargs="*", default=[], help="robot config dotlist, e.g. coupled=false")
    parser.add_argument("--search", type=int, default=0, help="random-search this many grasps")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    spec = load_robot(robot_config(args.robot, args.override))
    if args.search:
        score, found = search_grasp(spec, args.search, args.seed)
        print(f"worst lift {score:.3f} m: {json.dumps(found)}")
    else:
        res = run_grasp(spec)
        print(f"{args.robot}: box lifted {res['lift'][0]:.3f} m, lowest during the "
              f"{res['hold_seconds']:.0f} s hold {res['hold_min_lift'][0]:.3f} m, "
              f"coupling error {res['coupling_error']:.4f} rad")
