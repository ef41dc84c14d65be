"""Grasp check table: every hand x every grasp_lift object x both mass/friction corners, on mujoco-warp
through the env (``envs/grasp_check.py``): lifted / held / slip distance.

    OMP_NUM_THREADS=1 python benchmarks/grasp_check.py [--robots allegro,xhand,svh] [--objects ...]
    OMP_NUM_THREADS=1 python benchmarks/grasp_check.py --search 800 --refine 400 --robots xhand \\
        --objects 008_pudding_box     # find a grasp (classic MuJoCo), print it as yaml, then check it
        [--from-stored]               # ... refining the stored grasp (as most stored ones were)

``lifted``: the COM rose >= the task's lift_height (0.10 m) by the end of the lift; ``held``: it
stayed that high for the whole 2 s hold; ``slip``: how far the COM moved in the palm frame during
the hold. Corners: light_grippy = (mass x low end, friction x high end) of the task's randomisation,
heavy_slippery = (mass x high end, friction x low end).
"""

from __future__ import annotations

import argparse
import time
import warnings

import torch
import yaml

from envs import grasp_check
from trackrl_core.errors import ConfigError
from trackrl_core.stage import compose, to_dict, user_errors

ROBOTS = ("allegro", "xhand", "svh")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default=",".join(ROBOTS))
    parser.add_argument("--objects", default="", help="comma list; default: grasp_lift's objects")
    parser.add_argument("--corners", default=",".join(grasp_check.CORNERS))
    parser.add_argument("--search", type=int, default=0, help="random-search this many grasps first")
    parser.add_argument("--refine", type=int, default=400, help="Gaussian refinements after --search")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--from-stored", action="store_true",
                        help="with --search: start from the grasp in conf/grasp_check/<robot>.yaml")
    parser.add_argument("--override", nargs="*", default=[],
                        help="env Hydra overrides for every check, e.g. robot.hand_gains.torque=0.35")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    warnings.filterwarnings("ignore", message="Attaching a spec with an empty prefix")
    task_objects = to_dict(compose("env", ["task=grasp_lift"]))["task"]["objects"]
    objects = args.objects.split(",") if args.objects else task_objects
    corners = args.corners.split(",")
    bad = [o for o in objects if o not in task_objects] + [c for c in corners if c not in grasp_check.CORNERS]
    if bad:  # before any long work
        raise ConfigError(f"--objects/--corners: {bad} not known; grasp_lift objects: {task_objects}, "
                          f"corners: {list(grasp_check.CORNERS)}")
    rows = []
    t0 = time.perf_counter()
    for robot in args.robots.split(","):
        stored = grasp_check.load_grasps(robot)
        grasps = {} if args.search else stored
        for obj in objects:
            if args.search:
                start = stored.get(obj) if args.from_stored else None
                score, found = grasp_check.search(robot, obj, args.search, args.refine, args.seed,
                                                  start=start, log=print)
                print(f"# {robot} {obj}: classic score {score:.3f}")
                print(yaml.safe_dump({obj: found}, default_flow_style=None, sort_keys=False))
                grasps[obj] = found
            if obj not in grasps:
                print(f"{robot} {obj}: no grasp in conf/grasp_check/{robot}.yaml")
                continue
            for corner in corners:
                rows.append(grasp_check.check(robot, obj, corner, grasps[obj], args.override))
                r = rows[-1]
                print(f"{robot} {obj} {corner}: lift {r.lift:.3f} m, hold min {r.hold_min:.3f} m, "
                      f"slip {1000 * r.slip:.1f} mm", flush=True)
    held = sum(r.held for r in rows)
    print(f"\nmujoco-warp CPU, overrides {args.override or 'none'}: {held}/{len(rows)} held, "
          f"{time.perf_counter() - t0:.0f} s in all\n")
    print("| robot | object | corner | mass kg | friction | lifted | held 2 s | slip mm | lift m | "
          "coupling rad |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r.robot} | {r.obj} | {r.corner} | {r.mass:.3f} | {r.friction:.2f} | "
              f"{'yes' if r.lifted else 'no'} | {'yes' if r.held else 'no'} | {1000 * r.slip:.1f} | "
              f"{r.lift:.3f} | {r.coupling_error:.3f} |")


if __name__ == "__main__":
    with user_errors():
        main()
