"""Pictures of every registered robot in its home pose over the table: ``docs/robots/<name>.png``.

    MUJOCO_GL=osmesa python -m envs.robots.render [--out docs/robots] [--width 640 --height 480]

(osmesa: Debian's ``libosmesa6``; any MuJoCo GL backend works.) Each picture has two views: a
three-quarter view of arm and hand, and a close-up of the hand from the front, slightly below the palm (thumb visible).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import mujoco
import numpy as np

from envs import physics
from envs.robots.registry import known_robots, load_robot, robot_config

OUT = Path(__file__).resolve().parents[2] / "docs" / "robots"
# Robots pictured: every registered robot with its default config (custom needs an MJCF file).
SKIP = {"custom"}


def home_scene(robot) -> tuple[mujoco.MjModel, mujoco.MjData]:
    scene = mujoco.MjSpec()
    physics.apply_options(scene)
    physics.add_table(scene)
    physics.add_floor_and_light(scene)
    scene.visual.headlight.ambient = [0.35, 0.35, 0.35]
    robot.attach_to(scene)
    model = scene.compile()
    data = mujoco.MjData(model)
    for joint, value in robot.home_qpos.items():
        data.qpos[model.joint(joint).qposadr[0]] = value
    mujoco.mj_forward(model, data)
    return model, data


def render(robot, width: int = 640, height: int = 480) -> np.ndarray:
    model, data = home_scene(robot)
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    renderer = mujoco.Renderer(model, height, width)
    try:
        views = []
        palm = data.xpos[model.body(robot.palm_body).id]
        for lookat, distance, azimuth, elevation in (((-0.2, 0.0, 0.2), 1.5, 140, -22),
                                                     (tuple(palm - [0, 0, 0.04]), 0.42, 155, 8)):
            cam = mujoco.MjvCamera()
            cam.lookat[:] = lookat
            cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
            renderer.update_scene(data, cam)
            views.append(renderer.render().copy())
    finally:
        renderer.close()  # explicit: the destructor at interpreter exit prints a GL error
    return np.concatenate(views, axis=1)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--width", type=int, default=480)
    parser.add_argument("--height", type=int, default=400)
    args = parser.parse_args(argv)
    if not os.environ.get("MUJOCO_GL") and not os.environ.get("DISPLAY"):
        raise SystemExit("error: no display; run with MUJOCO_GL=osmesa (or egl) set before Python "
                         "starts (MuJoCo picks its GL backend at import)")
    import matplotlib.image

    args.out.mkdir(parents=True, exist_ok=True)
    for name in known_robots():
        if name in SKIP:
            continue
        robot = load_robot(robot_config(name))
        path = args.out / f"{name}.png"
        matplotlib.image.imsave(path, render(robot, args.width, args.height))
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
