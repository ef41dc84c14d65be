"""Retargeting command: human motion -> the robot's joint trajectories (``retargeted.mcap``).

    python -m trackrl.retarget                      # synthetic human motion -> allegro
    python -m trackrl.retarget robot=xhand device=cuda

The stage and its artifact are :mod:`runners.retarget` (the DAPG baseline's demonstrations); stage 1
is built first if its artifact is missing.
"""

from __future__ import annotations

import hydra

from runners.retarget import retargeted_artifact, summary
from trackrl_core.stage import CONF_DIR, note_output_dir, refusal_leaves, setup_torch, user_errors


@hydra.main(config_path=str(CONF_DIR), config_name="retarget", version_base="1.3")
def hydra_main(cfg) -> None:
    from trackrl_core.config_schema import RETARGET_COMMAND
    from trackrl_core.devices import resolve_device
    from trackrl_core.validation import validate

    note_output_dir()
    with user_errors():
        validate(cfg, RETARGET_COMMAND)   # every value typed and in range before stage 1 or the IK runs
        device = resolve_device(str(cfg["device"]))   # device=cuda without CUDA: one line, not a traceback
        setup_torch(device)
        art = retargeted_artifact(cfg, device=device)
        s = summary(art)
        print(f"[trackrl] {art.path}\n[trackrl] {s['robot']}: {s['sequences']} sequences, {s['frames']} frames, "
              f"fingertip error mean {s['error_mm']['mean']:.1f} mm / p95 {s['error_mm']['p95']:.1f} mm")


def main() -> None:
    """The command-line checks before Hydra composes (an internal config group, e.g. ``robot=_x``)."""
    import sys

    from trackrl_core.stage import check_internal_choices

    with user_errors():
        check_internal_choices(sys.argv[1:], "retarget")
    from trackrl_core.preempt import exit_quietly

    with exit_quietly(), refusal_leaves(sys.argv[1:]):   # a Ctrl-C while exiting: ignored; a refusal: no record
        hydra_main()


if __name__ == "__main__":
    main()
