"""Videos of a recorded rollout: MuJoCo's offscreen ``Renderer`` over :class:`envs.replay.HostReplay`.

    frames = render_frames(env.mj_model, arrays, render_cfg)   # [T, H, W, 3] uint8, world render_cfg.world
    write_mp4(path, frames, fps=1 / float(arrays["dt"]))       # H.264 (PyAV's bundled FFmpeg), atomic
    tensorboard_video(writer, "Video/rollout", frames, step, fps, width=320)   # animated GIF summary

Each frame shows the world at one step with the robot's mapped fingertips kʳ (blue spheres) and
Π_h's predictions k̂ʰ for the same step (orange), under a free camera that looks at the midpoint of
hand and target object and backs off with their separation (smoothed over frames). The GL backend
is MuJoCo's ``MUJOCO_GL``, read when Python imports mujoco (entry points call
:func:`trackrl_core.stage.headless_gl` first).
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from envs.replay import HostReplay
from trackrl_core.atomic import atomic_path
from trackrl_core.errors import ConfigError
from trackrl_core.foxglove import FINGERTIPS_RGBA, PREDICTION_RGBA


def _camera(cam, target: np.ndarray, distance: float, c: dict) -> None:
    cam.lookat[:] = target
    cam.distance = distance
    cam.azimuth, cam.elevation = float(c["azimuth"]), float(c["elevation"])


def _add_spheres(scene, points: np.ndarray, radius: float, rgba) -> None:
    import mujoco

    for p in points:
        if scene.ngeom >= scene.maxgeom or not np.all(np.isfinite(p)):
            continue
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE,
                            np.array([radius, 0.0, 0.0]), np.asarray(p, np.float64),
                            np.eye(3).reshape(-1), np.asarray(rgba, np.float32))
        scene.ngeom += 1


def render_frames(model, arrays: dict, cfg: dict) -> np.ndarray:
    """Frames [T, height, width, 3] (uint8) of world ``cfg["world"]`` of the recorded ``arrays``."""
    import mujoco

    w, steps = int(cfg["world"]), arrays["qpos"].shape[0]
    if not 0 <= w < arrays["qpos"].shape[1]:
        raise ConfigError(f"render.world={w}: the rollout recorded {arrays['qpos'].shape[1]} world(s)")
    width, height = int(cfg["width"]), int(cfg["height"])
    if width < 16 or height < 16 or width % 2 or height % 2:
        raise ConfigError(f"render.width/height={width}x{height}: need even sizes >= 16 (H.264 4:2:0)")
    replay = HostReplay(model, arrays["variant_geoms"])
    replay.model.vis.global_.offwidth = max(replay.model.vis.global_.offwidth, width)
    replay.model.vis.global_.offheight = max(replay.model.vis.global_.offheight, height)
    replay.model.vis.headlight.ambient[:] = float(cfg["headlight"]["ambient"])
    replay.model.vis.headlight.diffuse[:] = float(cfg["headlight"]["diffuse"])
    mk, cam_cfg = cfg["markers"], cfg["camera"]
    slots = arrays["rewarded"].astype(bool) if mk["rewarded_only"] else np.ones(arrays["fingertips"].shape[2], bool)
    try:
        renderer = mujoco.Renderer(replay.model, height, width)
    except Exception as e:  # no GL context: say which backend and how to get one
        raise ConfigError(f"cannot render with MUJOCO_GL={os.environ.get('MUJOCO_GL', '(unset)')}: {e} "
                          f"(headless: MUJOCO_GL=egl with Mesa's libEGL, or MUJOCO_GL=osmesa with libosmesa6)") from None
    frames = np.zeros((steps, height, width, 3), np.uint8)
    cam = mujoco.MjvCamera()
    target, distance = None, None
    try:
        for t in range(steps):
            replay.pose(arrays, t, w)
            hand = arrays["fingertips"][t, w].mean(0)
            obj = arrays["object_pos"][t, w, 0]
            new_target = (hand + obj) / 2
            new_distance = float(cam_cfg["min_distance"]) + float(cam_cfg["distance_per_m"]) * float(np.linalg.norm(hand - obj))
            a = 1.0 if target is None or arrays["done"][max(t - 1, 0), w] else float(cam_cfg["smoothing"])
            target = new_target if target is None else (1 - a) * target + a * new_target
            distance = new_distance if distance is None else (1 - a) * distance + a * new_distance
            _camera(cam, target, distance, cam_cfg)
            renderer.update_scene(replay.data, cam)
            _add_spheres(renderer.scene, arrays["fingertips"][t, w][slots], float(mk["fingertip_radius"]), FINGERTIPS_RGBA)
            _add_spheres(renderer.scene, arrays["prediction"][t, w][slots], float(mk["prediction_radius"]), PREDICTION_RGBA)
            frames[t] = renderer.render()
    finally:
        renderer.close()  # explicit: its destructor at interpreter exit prints a GL error
    return frames


def write_mp4(path: str | os.PathLike, frames: np.ndarray, fps: float) -> Path:
    """H.264 mp4 (yuv420p) of ``frames`` [T, H, W, 3] uint8, written to a temporary file and renamed."""
    import av

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, suffix=".mp4") as tmp:   # av picks the container by the extension
        with av.open(str(tmp), "w") as container:
            stream = container.add_stream("libx264", rate=max(1, int(round(fps))))
            stream.height, stream.width = frames.shape[1:3]
            stream.pix_fmt = "yuv420p"
            for img in frames:
                for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)
    return path


def gif_bytes(frames: np.ndarray, fps: float, width: int) -> tuple[bytes, int, int]:
    """An animated GIF of ``frames`` scaled to ``width``; returns (bytes, height, width)."""
    from PIL import Image

    h, w = frames.shape[1:3]
    size = (int(width), max(2, int(round(h * width / w))))
    images = [Image.fromarray(f).resize(size, Image.BILINEAR) for f in frames]
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:],
                   duration=int(round(1000 / fps)), loop=0)
    return buf.getvalue(), size[1], size[0]


def tensorboard_video(writer, tag: str, frames: np.ndarray, step: int, fps: float, width: int) -> None:
    """The frames as an animated GIF image summary (TensorBoard's video format; ``add_video`` would
    need moviepy for the same GIF). Writers other than TensorBoard's are skipped: rsl-rl's W&B and
    Neptune writers upload the mp4 files of the run folder themselves."""
    from torch.utils.tensorboard import SummaryWriter

    if not isinstance(writer, SummaryWriter):
        return
    from tensorboard.compat.proto.summary_pb2 import Summary

    data, h, w = gif_bytes(frames, fps, width)
    image = Summary.Image(height=h, width=w, colorspace=3, encoded_image_string=data)
    writer._get_file_writer().add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]), step)
