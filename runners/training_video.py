"""``trackrl.run video=true``: a video of the training rollouts every ``video_interval`` iterations.

mjlab's ``--video --video-interval`` convention, counted in learning iterations: the first
``video_length`` env steps of iterations 0, N, 2N, ... (counted from the run's first iteration, a
resumed run continuing the count) are recorded for world ``render.world`` (the policy as it trains:
stochastic actions, resets as they happen), rendered (:mod:`envs.video`) and written to
``<run folder>/videos/iter_<it>.mp4`` and to TensorBoard (``Video/train``, an animated GIF). A clip
longer than one iteration's steps spans the following iterations.
"""

from __future__ import annotations

from pathlib import Path

from runners.rollout import Recorder
from trackrl_core.errors import ConfigError


class TrainingVideo:
    """A step hook for :class:`runners.runner.InstrumentedEnv` (``ienv.step_hooks.append(video)``)."""

    def __init__(self, env, pi_h, *, run_dir: Path, interval: int, length: int, steps_per_iteration: int,
                 start_iteration: int, render: dict, writer=lambda: None):
        if int(interval) < 1 or int(length) < 1:
            raise ConfigError(f"video_interval={interval}, video_length={length}: both must be >= 1")
        self.env, self.render_cfg, self.writer = env, render, writer
        self.folder = Path(run_dir) / "videos"
        self.interval, self.length, self.per_it = int(interval), int(length), int(steps_per_iteration)
        self.start = int(start_iteration)
        self.recorder = Recorder(env, pi_h, worlds=int(render["world"]) + 1)
        self.steps = 0
        self.clip_iteration: int | None = None
        self.written: list[Path] = []

    def __call__(self, rewards, dones) -> None:
        it, first_step = divmod(self.steps, self.per_it)
        it += self.start
        self.steps += 1
        if self.clip_iteration is None and first_step == 0 and it % self.interval == 0:
            self.clip_iteration = it
        if self.clip_iteration is None:
            return
        self.recorder.record(rewards, dones)
        if len(self.recorder) >= self.length:
            self.flush()

    def flush(self) -> Path | None:
        """Render and write the clip being recorded (also called when training ends mid-clip)."""
        from envs.video import render_frames, tensorboard_video, write_mp4

        if self.clip_iteration is None or not len(self.recorder):
            return None
        arrays = self.recorder.arrays()
        fps = 1.0 / float(arrays["dt"])
        frames = render_frames(self.env.mj_model, arrays, self.render_cfg)
        path = write_mp4(self.folder / f"iter_{self.clip_iteration}.mp4", frames, fps)
        tensorboard_video(self.writer(), "Video/train", frames, self.clip_iteration, fps,
                          int(self.render_cfg["tensorboard_width"]))
        print(f"[trackrl] training video: {path}")
        self.written.append(path)
        self.recorder.clear()
        self.clip_iteration = None
        return path
