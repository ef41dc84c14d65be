# @package _global_
# The paper's "Performance across robot embodiments" (Fig. multiembodiments, top): grasp_lift x
# {allegro, xhand, svh} x {ours, dense, task} x 3 seeds. Each robot's PPO lr cap comes from its yaml.
#   python -m trackrl.run -m +experiment=paper_embodiments scale=gpu [hydra/launcher=slurm]
#   python -m trackrl.report outputs/multirun/paper_embodiments/<stamp>
defaults:
  - override /task: grasp_lift
experiment: paper_embodiments
hydra:
  sweeper:
    params:
      robot: allegro,xhand,svh
      reward: ours,dense,task
      seed: 0,1,2
  sweep:
    dir: outputs/multirun/${experiment}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}-${hydra:runtime.choices.task}-${hydra:runtime.choices.robot}-${hydra:runtime.choices.reward}-seed${seed}
