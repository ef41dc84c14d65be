# Watch a trained policy: python -m trackrl.play run=<run folder> [checkpoint=<file>] [video=true]
#   [viewer=true] [num_envs=N] [steps=N]
# Loads the run's own saved config (run.mcap's, else .hydra/config.yaml) and checkpoint, resets the
# worlds and rolls the deterministic policy out; writes play.mp4 and play.mcap (Foxglove: the layout
# docs/foxglove_layout.json) into `out`.
defaults:
  - render: default      # play.mp4: size, camera, markers (conf/render/default.yaml)
  - _self_
  - override hydra/job_logging: disabled     # play writes only its own files
  - override hydra/hydra_logging: disabled

run: null                # the run folder (trackrl.run's hydra.run.dir): run.mcap or .hydra/config.yaml, model_<it>.pt
checkpoint: null         # a model_<it>.pt (a path, or a file name inside the run folder); null: the newest
out: null                # folder for play.mp4 / play.mcap; null: <run>/play/<date_time> (a kept models/<name>: outputs/play/<name>/<date_time>)
num_envs: 1              # worlds simulated
worlds: 1                # worlds recorded in play.mcap (side by side in Foxglove, world_spacing m apart)
world_spacing: 1.2
steps: 200               # control steps (10 s at 20 Hz); episodes that end reset, as in training
video: true              # play.mp4 of world render.world
viewer: false            # true: MuJoCo's interactive viewer follows the rollout (needs a display)
device: auto             # auto (cuda if available, else cpu) | cpu | cuda[:N]
seed: 0                  # the play's own seed (object choice, placements)

hydra:
  output_subdir: null
  run:
    dir: .
  job:
    chdir: false
