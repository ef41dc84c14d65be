"""Stage 2 command: train Π_h on ``human_motion.mcap`` and write ``predictor.mcap``.

    python -m predictor.train                     # conf/predictor_train.yaml (predictor=paper)
    python -m predictor.train predictor=tiny device=cpu

Stage 1 is built first if its artifact is missing; a cache hit does nothing. The job is
:func:`predictor.build.predictor_artifact`; TensorBoard scalars go to the Hydra run folder.
A stop signal (:mod:`trackrl_core.preempt`) ends training after the current epoch with its checkpoint.
"""

from __future__ import annotations

from pathlib import Path

import sys

import hydra
from hydra.core.hydra_config import HydraConfig

from trackrl_core import preempt
from predictor.build import predictor_artifact
from trackrl_core.stage import CONF_DIR, check_run_dir, note_output_dir, refusal_leaves, user_errors


def main() -> None:
    """Refuse an unwritable hydra.run.dir before Hydra fails on it with a traceback."""
    with refusal_leaves(sys.argv[1:]):   # a refused launch: no folder or record of it left
        _launch()


def _launch() -> None:
    with user_errors():
        check_run_dir(sys.argv[1:], "predictor_train")
    from trackrl_core.preempt import exit_quietly

    with exit_quietly():   # a Ctrl-C while exiting: ignored (trackrl_core.preempt)
        hydra_main()


@hydra.main(config_path=str(CONF_DIR), config_name="predictor_train", version_base="1.3")
def hydra_main(cfg) -> None:
    note_output_dir()
    with preempt.stop_on_signals(), user_errors():
        predictor_artifact(cfg, tb_dir=Path(HydraConfig.get().runtime.output_dir) / "tensorboard")


if __name__ == "__main__":
    main()
