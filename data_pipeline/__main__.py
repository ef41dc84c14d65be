"""``python -m data_pipeline [source=dexycb source.root=...] [force=true] [strict=true]``"""

import sys

import hydra

from data_pipeline.build import build_human_motion
from trackrl_core.stage import CONF_DIR, check_run_dir, note_output_dir, refusal_leaves, user_errors


def main() -> None:
    """Refuse an unwritable hydra.run.dir before Hydra fails on it with a traceback."""
    with refusal_leaves(sys.argv[1:]):   # a refused launch: no folder or record of it left
        _launch()


def _launch() -> None:
    with user_errors():
        check_run_dir(sys.argv[1:], "data_pipeline")
    from trackrl_core.preempt import exit_quietly

    with exit_quietly():   # a Ctrl-C while exiting: ignored (trackrl_core.preempt)
        hydra_main()


@hydra.main(config_path=str(CONF_DIR), config_name="data_pipeline", version_base="1.3")
def hydra_main(cfg) -> None:
    note_output_dir()
    with user_errors():
        build_human_motion(cfg)


if __name__ == "__main__":
    main()
