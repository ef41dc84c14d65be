# @package _global_
# One GPU (H100/H200): grasp_lift x allegro at 16k worlds; ~8 min budget per run.
num_envs: 16384
device: cuda
agent:
  max_iterations: 300
  save_interval: 100
  minibatch_size: 32768  # released code; 16k worlds x 10 steps = 163840 -> 5 minibatches
  algorithm:
    use_mixed_precision: true   # rsl-rl's bf16 autocast of the PPO update: 106k -> 136k agent steps/s on an
                                # H100 (benchmarks/RESULTS.md, e2e_speed); its effect on learning is not measured
eval:
  steps: 200
