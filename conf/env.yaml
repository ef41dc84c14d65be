# TrackEnv (envs/env.py): task x robot x sim x reward preset. `python benchmarks/env_speed.py` and
# tests compose this; the PPO stage composes it into its own config.
defaults:
  - task: grasp_lift
  - robot: allegro
  - sim: default
  - reward: dense
  - _self_

num_envs: 64
device: cpu          # cpu | cuda | cuda:N (warp device of the same name)
seed: 0
episode_length: 600  # control steps (30 s at 20 Hz)
