"""Stage 3 entry point: PPO (rsl-rl) with the paper's tracking reward.

    python -m trackrl.run                                   # grasp_lift x allegro, reward=ours
    python -m trackrl.run scale=demo                        # the embedded CPU demo (few worlds/iterations)
    python -m trackrl.run hydra.run.dir=<run folder>                    # continue a stopped run with its saved config
    python -m trackrl.run -m reward=ours,dense,task seed=0,1,2          # one folder per job
    torchrun --nproc_per_node=2 -m trackrl.run device=cuda scale=gpu    # 2 GPUs (runners.distributed)

Each run folder holds rsl-rl's TensorBoard logs, checkpoints ``model_<it>.pt``, ``policy.onnx`` and
``run.mcap`` (schema: :mod:`runners.run_artifact`). The work is :func:`runners.train.train`. A stop
signal (preemption, a time limit: :mod:`trackrl_core.preempt`) ends it after the current iteration with a
checkpoint, and launched again in its folder it continues (``resume: auto``, :mod:`runners.resume`).
"""

from __future__ import annotations

from trackrl_core.stage import CONF_DIR, headless_gl, user_errors

headless_gl()  # before mujoco is imported: video=true renders offscreen

import hydra  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

import runners.distributed  # noqa: F401,E402  (registers the ${launch_time:} resolver of hydra.run.dir)
from trackrl_core import preempt  # noqa: E402


def main() -> None:
    """Lock a typed run folder, restore a relaunch's saved config or refuse it, before Hydra writes."""
    import sys

    from runners import launch

    with preempt.exit_quietly(), user_errors(), launch.guard(sys.argv[1:]) as args:   # the typed folder locked,
        sys.argv[1:] = args                                     # a refusal undone (runners.launch)
        hydra_main()
        launch.end_of_sweep()   # a sweep whose jobs failed: each named, and a failed exit


@hydra.main(config_path=str(CONF_DIR), config_name="run", version_base="1.3")
def hydra_main(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from runners import launch
    from runners.train import train

    hc = HydraConfig.get()   # a stop signal: checkpoint, exit (trackrl_core.preempt); a refused sweep job: the others run
    with preempt.stop_on_signals(), user_errors(), launch.sweep_job(hc.runtime.output_dir, hc.mode == RunMode.MULTIRUN):
        result = train(cfg, run_dir=hc.runtime.output_dir)
        if result.artifact is None:  # a torchrun rank != 0: rank 0 wrote the files
            return
        print(f"[trackrl] run folder:   {result.run_dir}")
        print(f"[trackrl] run artifact: {result.artifact}")
        print(f"[trackrl] ONNX policy:  {result.onnx}")
        print(f"[trackrl] TensorBoard:  tensorboard --logdir {result.run_dir}")


if __name__ == "__main__":
    main()
