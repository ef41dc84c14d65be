# Kinematic retargeting (the retargeting + DAPG baseline's demos) -> retargeted.mcap
#   python -m trackrl.retarget                      # synthetic human motion -> allegro
#   python -m trackrl.retarget robot=xhand device=cuda
#   python -m trackrl.retarget -m robot=allegro,xhand,svh
# Cached by key on (ik, robot, human_motion digest); stage 1 is built first if missing.
defaults:
  - paths: default       # artifacts_dir (conf/paths/default.yaml)
  - source: synthetic
  - preprocess: default
  - robot: allegro
  - retarget_ik@ik: default
  - _self_

device: cpu
force: false
strict: false

hydra:
  run:
    dir: outputs/retarget/${hydra:runtime.choices.robot}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/retarget/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}-${hydra:runtime.choices.robot}
  job:
    chdir: false
