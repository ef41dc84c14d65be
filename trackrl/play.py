"""Watch a trained policy: ``python -m trackrl.play run=<run folder>``.

    python -m trackrl.play run=outputs/run/grasp_lift-allegro-ours/<date>            # play.mp4 + play.mcap
    python -m trackrl.play run=<folder> checkpoint=model_49.pt steps=400 num_envs=4 worlds=4
    python -m trackrl.play run=<folder> viewer=true video=false                     # MuJoCo's viewer (display)

Open ``play.mcap`` in Foxglove with the layout ``docs/foxglove_layout.json``. Config:
``conf/play.yaml``; the work is :func:`runners.play.play`.
"""

from __future__ import annotations

from trackrl_core.stage import CONF_DIR, headless_gl, user_errors

headless_gl()  # before mujoco is imported: play.mp4 renders offscreen

import hydra  # noqa: E402
from omegaconf import DictConfig  # noqa: E402


@hydra.main(config_path=str(CONF_DIR), config_name="play", version_base="1.3")
def hydra_main(cfg: DictConfig) -> None:
    from runners.play import play

    with user_errors():
        result = play(cfg)
        s = result.summary
        num = lambda v, unit="": "n/a" if v is None else f"{v:.3g}{unit}"
        print(f"[trackrl] played {s['steps']} steps of {s['checkpoint']} (iteration {s['iteration']}): mean "
              f"reward {num(s['mean_reward'])}, success rate {num(s['success_rate'])}, Π_h error {num(s['pred_err_mm'], ' mm')}")
        if result.video is not None:
            print(f"[trackrl] video:   {result.video}")
        print(f"[trackrl] Foxglove: {result.mcap}  (layout: docs/foxglove_layout.json)")


def main() -> None:
    """The command-line checks before Hydra composes (an internal config group, e.g. ``robot=_x``)."""
    import sys

    from trackrl_core.stage import check_internal_choices

    with user_errors():
        check_internal_choices(sys.argv[1:], "play")
    from trackrl_core.preempt import exit_quietly

    with exit_quietly():   # a Ctrl-C while exiting: ignored (trackrl_core.preempt)
        hydra_main()


if __name__ == "__main__":
    main()
