# Stage 1: human hand + object motion (DexYCB raw layout) -> <artifacts_dir>/human_motion/<key>/human_motion.mcap
#   python -m data_pipeline                                      # synthetic data in the DexYCB layout
#   python -m data_pipeline source=dexycb source.root=/data/dex-ycb
# The cache key hashes `source` + `preprocess` (+ schema version), never artifacts_dir/force/strict.
defaults:
  - paths: default       # artifacts_dir (conf/paths/default.yaml)
  - source: synthetic
  - preprocess: default
  - _self_

force: false     # rebuild the artifact (and regenerate synthetic data) even on a cache hit
strict: false    # a problem in one sequence is fatal instead of skipping it with a warning

hydra:
  run:
    dir: outputs/hydra/data_pipeline/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
