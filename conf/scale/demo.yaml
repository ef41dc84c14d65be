# @package _global_
# The embedded CPU demo (`make demo`): tiny Π_h, few worlds, a short PPO run (2-core box).
defaults:
  - override /predictor: tiny
num_envs: 8
episode_length: 200
agent:
  max_iterations: 20
  save_interval: 10
  minibatch_size: 40     # 8 worlds x 10 steps -> 2 minibatches
eval:
  steps: 40
