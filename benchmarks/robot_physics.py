"""Physics throughput of each robot on mujoco-warp: world-steps/s of N worlds (default 64).

    OMP_NUM_THREADS=1 python benchmarks/robot_physics.py [--nworld 64] [--device cpu] [--calls 20]

Scene per robot: table + 5.5 cm box + arm/hand at home, servo targets held at home with the hand
half closed, so contacts (box-table, no hand contact) are few; plus a "random" column where the
targets follow uniform random actions (20 Hz), which brings table/box contacts. Each call runs one
control step (conf/sim/default.yaml: 6 physics steps of 1/120 s) captured into a warp graph.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
import torch

from envs import physics
from envs.robots import load_robot, scripted
from envs.robots.registry import robot_config
from envs.robots.warpsim import WarpSim

VARIANTS = {"allegro": [], "xhand": [], "svh": [], "svh_uncoupled": ["coupled=false"]}


def bench(variant: str, nworld: int, device: str, calls: int) -> dict:
    robot = load_robot(robot_config(variant.split("_")[0], VARIANTS[variant]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = scripted.grasp_scene(robot).compile()
    qpos0 = scripted.home_qpos0(robot, model)
    act = scripted.actuator_ids(robot, model)
    ctrl = np.zeros((nworld, model.nu), np.float32)
    ctrl[:, act] = robot.home_ctrl()
    sim = WarpSim(model, nworld, steps_per_call=physics.CONTROL_DECIMATION, device=device,
                  qpos0=qpos0, ctrl0=ctrl[0], nconmax=96, njmax=384)
    out = {"variant": variant, "nq": model.nq, "nu": model.nu}
    for mode in ("hold", "random"):
        sim.reset(qpos0, ctrl[0])
        gen = torch.Generator().manual_seed(0)
        arm = torch.tensor(ctrl[:, act[:len(robot.arm_actuators)]])
        sim.step()  # warm
        elapsed = 0.0
        for _ in range(calls):
            if mode == "random":
                target = robot.action_to_ctrl(torch.rand(nworld, robot.num_actions, generator=gen) * 2 - 1, arm)
                arm = target[:, :len(robot.arm_actuators)]
                ctrl[:, act] = target.numpy()
                sim.set_ctrl(ctrl)
            t0 = time.perf_counter()
            sim.step()
            sim.d.qpos.numpy()  # synchronise (CUDA); a no-op copy on CPU
            elapsed += time.perf_counter() - t0
        out[mode] = nworld * calls * physics.CONTROL_DECIMATION / elapsed
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nworld", type=int, default=64)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--calls", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = [bench(v, args.nworld, args.device, args.calls) for v in VARIANTS]
    print(f"\nmujoco-warp, device={args.device}, {args.nworld} worlds, dt {physics.TIMESTEP:.5f} s, "
          f"graph-captured control steps of {physics.CONTROL_DECIMATION} physics steps")
    print(f"{'robot':<15}{'nq':>4}{'nu':>4}{'hold world-steps/s':>20}{'random world-steps/s':>22}")
    for r in rows:
        print(f"{r['variant']:<15}{r['nq']:>4}{r['nu']:>4}{r['hold']:>20.0f}{r['random']:>22.0f}")


if __name__ == "__main__":
    main()
