# @package _global_
# The paper's "Comparison to baselines" (Fig. multiembodiments, bottom) and the supplement's table of
# baselines with dense rewards: grasp_lift x allegro x {ours, amp, dapg} (sparse task reward) and
# {amp_dense, dapg_dense}, 3 seeds each (15 runs).
#   python -m trackrl.run -m +experiment=paper_baselines scale=gpu [hydra/launcher=slurm]
#   python -m trackrl.report outputs/multirun/paper_baselines/<stamp>
# DAPG's demos (retargeted.mcap) are built once by the first dapg job and found by the others (cache).
defaults:
  - override /task: grasp_lift
  - override /robot: allegro
experiment: paper_baselines
hydra:
  sweeper:
    params:
      reward: ours,amp,dapg,amp_dense,dapg_dense
      seed: 0,1,2
  sweep:
    dir: outputs/multirun/${experiment}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}-${hydra:runtime.choices.task}-${hydra:runtime.choices.robot}-${hydra:runtime.choices.reward}-seed${seed}
