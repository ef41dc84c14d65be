# @package _global_
# paper_baselines at scale=smoke (conf/scale/smoke.yaml: 4 worlds, 2 iterations) with 2 seeds: the whole sweep +
# report path in CPU minutes. Numbers mean nothing.
#   python -m trackrl.run -m +experiment=paper_baselines_smoke && python -m trackrl.report outputs/multirun/paper_baselines_smoke/<stamp>
defaults:
  - paper_baselines
  - override /scale: smoke
  - _self_
experiment: paper_baselines_smoke
hydra:
  sweeper:
    params:
      seed: 0,1
