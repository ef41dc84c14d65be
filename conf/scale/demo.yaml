# @package _global_
# The embedded CPU demo (`make demo`): tiny Π_h, 16 worlds, a short PPO run (2-core box, empty
# artifact folders, another job beside it: stage 1 11 s, stage 2 16.5 min — 2400 steps on the clips and
# their lead-ins — and stage 3 42 s; benchmarks/RESULTS.md).
defaults:
  - override /predictor: tiny
num_envs: 16
episode_length: 200
agent:
  max_iterations: 50
  save_interval: 25
  minibatch_size: 80     # 16 worlds x 10 steps -> 2 minibatches
eval:
  steps: 60
