# @package _global_
# The embedded CPU demo (`make demo`): tiny Π_h, 16 worlds, a short PPO run (2-core box: ~1 min of
# PPO after stages 1-2; measured 4.5 min end to end from empty artifact folders with 8 worlds x 20 it).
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
