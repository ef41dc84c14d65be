# @package _global_
# One GPU (H100/H200): grasp_lift x allegro at 16k worlds; ~8 min budget per run.
num_envs: 16384
device: cuda
agent:
  max_iterations: 300
  save_interval: 100
  minibatch_size: 32768  # released code; 16k worlds x 10 steps = 163840 -> 5 minibatches
eval:
  steps: 200
