# TrackEnv (envs/env.py): task x robot x sim x reward preset. `python benchmarks/env_speed.py` and
# tests compose this; conf/run.yaml (the PPO stage) includes it in its defaults. A reward preset that
# names commands (reward=ours: Π_h) needs the stage-3 assembly to hand them over (runners/stage3.py).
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
