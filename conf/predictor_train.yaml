# Stage 2: the human-motion predictor Π_h -> <artifacts_dir>/predictor/<key>/predictor.mcap
#   python -m predictor.train                       # paper model on stage-1 defaults (synthetic)
#   python -m predictor.train predictor=tiny        # small model, minutes on a CPU
#   python -m predictor.train predictor.train.input_noise=0.0 device=cuda
# Stage 1 runs first only if its artifact (key: source + preprocess) is missing.
# Cache key: hash(predictor group, human_motion digest, schema version); never device/force/resume.
defaults:
  - paths: default       # artifacts_dir (conf/paths/default.yaml)
  - source: synthetic
  - preprocess: default
  - predictor: paper
  - _self_

device: auto     # auto (cuda if available, else cpu) | cpu | cuda | cuda:N
force: false     # retrain stage 2 even on a cache hit (stage 1 is reused)
resume: true     # continue from this key's last epoch checkpoint if one exists
progress: true   # tqdm bar

hydra:
  run:
    dir: outputs/hydra/predictor/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
