# Sourced by the GPU burst scripts (gpu_results.sh, gpu_burst.sh) with $res set: a timestamped
# progress.log, one log per phase, and the card's name first.
log() { echo "[$(date -u +%T)] $*" | tee -a "$res/progress.log"; }
phase() {  # phase NAME CMD... : run it, its output in NAME.log, its status and time in progress.log
    local name=$1; shift
    log "start $name: $*"
    local t0=$SECONDS
    "$@" > "$res/$name.log" 2>&1
    local rc=$?
    log "end $name: rc=$rc, $((SECONDS - t0)) s"
    return $rc
}
start_burst() {  # the card's name into gpu.txt, then stage 1 (a cache hit when its artifact is carried)
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader > "$res/gpu.txt" 2>&1
    log "gpu: $(cat "$res/gpu.txt")"
    phase stage1 python -m data_pipeline || { log "stage 1 failed: stop"; exit 1; }
}
