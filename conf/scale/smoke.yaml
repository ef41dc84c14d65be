# @package _global_
# CPU smoke scale for the experiment sweeps (conf/experiment/*_smoke.yaml, tests/test_sweep.py):
# a tiny Π_h (2 epochs), 4 worlds, 20-step episodes, 2 PPO iterations of 4 steps. Seconds per run on
# the 2-core box after the env's first build; the numbers it produces mean nothing.
defaults:
  - override /predictor: tiny
predictor:
  model: {context: 4, hidden: 32, pointnet: [16, 32]}
  train: {window: 16, batch_size: 8, warmup_steps: 10, epochs: 2}
  eval: {stride: 6, horizons: [2, 5], guidance: {horizons: [5], hold_steps: 5}}
num_envs: 4
episode_length: 20
agent:
  max_iterations: 2
  save_interval: 1
  num_steps_per_env: 4
  minibatch_size: 16
  algorithm: {num_learning_epochs: 2}
  actor: {hidden_dims: [32, 32]}
  critic: {hidden_dims: [32, 32]}
eval:
  steps: 3
