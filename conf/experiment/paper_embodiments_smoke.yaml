# @package _global_
# paper_embodiments at scale=smoke (conf/scale/smoke.yaml: 4 worlds, 2 iterations) with 2 seeds: the whole sweep +
# report path in CPU minutes. Numbers mean nothing.
#   python -m trackrl.run -m +experiment=paper_embodiments_smoke && python -m trackrl.report outputs/multirun/paper_embodiments_smoke/<stamp>
defaults:
  - paper_embodiments
  - override /scale: smoke
  - _self_
experiment: paper_embodiments_smoke
hydra:
  sweeper:
    params:
      seed: 0,1
