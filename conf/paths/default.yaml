# @package _global_
# Where the stages' cached artifacts live: <artifacts_dir>/<stage>/<key>/<stage>.mcap (trackrl_core/cache.py).
# Every primary config (run, data_pipeline, predictor_train, retarget) takes this group; override on the
# command line (artifacts_dir=/data/trackrl) or with the TRACKRL_ARTIFACTS environment variable.
artifacts_dir: ${oc.env:TRACKRL_ARTIFACTS,outputs/artifacts}
