# @package _global_
# The paper's "Comparison across tasks" (Results, Fig. exp1): four tasks x {ours, dense, task} x 3 seeds, Allegro.
#   python -m trackrl.run -m +experiment=paper_tasks scale=gpu                  # 36 runs, one after another
#   python -m trackrl.run -m +experiment=paper_tasks scale=gpu hydra/launcher=slurm   # one Slurm job each
#   python -m trackrl.report outputs/multirun/paper_tasks/<stamp>               # curves + table
# (`+experiment`: conf/run.yaml has no experiment default. Command-line sweeps win over these lists,
# e.g. `seed=0` runs one seed.)
defaults:
  - override /robot: allegro
experiment: paper_tasks
hydra:
  sweeper:
    params:
      task: grasp_lift,grasp_lift_clutter,lift_throw,cabinet
      reward: ours,dense,task
      seed: 0,1,2
  sweep:
    dir: outputs/multirun/${experiment}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}-${hydra:runtime.choices.task}-${hydra:runtime.choices.robot}-${hydra:runtime.choices.reward}-seed${seed}
