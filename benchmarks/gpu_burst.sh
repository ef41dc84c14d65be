#!/usr/bin/env bash
# One detached GPU burst: the speed figures first (the card idle), then the long learning runs,
# which continue across bursts through the project's own resume.
#
#   bash benchmarks/gpu_burst.sh RESULTS_DIR RUNS_DIR MINUTES
#
#   phase env_speed   grasp_lift x allegro at ENV_SIZES worlds (compiles warp's kernels first)
#   phase e2e_speed   python benchmarks/e2e_speed.py $E2E_ARGS (skipped when E2E_ARGS is empty)
#   phase ppo_<name>  python -m trackrl.run scale=gpu ... hydra.run.dir=RUNS_DIR/<name> for
#                     dense and ours (MINUTES of learning each) and task (TASK_MINUTES, the control),
#                     side by side on the one card; a folder that holds checkpoints is continued
#                     (resume=true: the newest model_<it>.pt, its curves and RNG state)
#
#   LONG_ARGS="k=v ..."   overrides for every long run (e.g. the exploration settings under test)
#   EXTRA="NAME=REWARD k=v ...|..."  more long runs beside them (e.g. the reset curriculum)
#   WORLDS=16384  ENV_SIZES=1024,4096,16384  TASK_MINUTES=MINUTES/2  E2E_TIMEOUT=480 (s)  SKIP_SPEED=1
#
# RESULTS_DIR gets progress.log (a line per phase with its time), a log per phase, gpu.txt and
# env_speed.txt / e2e_speed.json. benchmarks/pack_results.sh packs both folders for the trip back
# (the newest checkpoint of each run only).
set -uo pipefail
res=${1:?usage: gpu_burst.sh RESULTS_DIR RUNS_DIR MINUTES}
runs=${2:?usage: gpu_burst.sh RESULTS_DIR RUNS_DIR MINUTES}
minutes=${3:?usage: gpu_burst.sh RESULTS_DIR RUNS_DIR MINUTES}
worlds=${WORLDS:-16384}
task_minutes=${TASK_MINUTES:-$(python -c "print($minutes / 2)")}
mkdir -p "$res" "$runs"
# shellcheck source=benchmarks/burst_lib.sh
source "$(dirname "$0")/burst_lib.sh"
start_burst
if [ "${SKIP_SPEED:-0}" != 1 ]; then
    phase env_speed timeout 300 python benchmarks/env_speed.py --device cuda --num-envs "${ENV_SIZES:-1024,4096,16384}" \
        --tasks grasp_lift --robots allegro
    if [ -n "${E2E_ARGS:-}" ]; then
        # shellcheck disable=SC2086  # E2E_ARGS is meant to split on spaces
        phase e2e_speed timeout "${E2E_TIMEOUT:-480}" python benchmarks/e2e_speed.py --device cuda --num-envs "$worlds" \
            --out "$res/e2e_speed.json" $E2E_ARGS
    fi
else
    phase warm_kernels python benchmarks/env_speed.py --device cuda --num-envs 64 --steps 2 --warmup 2 \
        --tasks grasp_lift --robots allegro
fi
long_run() {  # long_run NAME REWARD MINUTES EXTRA...: a new run, or the continuation of RUNS_DIR/NAME
    local name=$1 reward=$2 mins=$3; shift 3
    local cont=()
    compgen -G "$runs/$name/model_*.pt" > /dev/null && cont=(resume=true)
    # shellcheck disable=SC2086  # LONG_ARGS is meant to split on spaces
    phase "ppo_$name" python -m trackrl.run scale=gpu reward="$reward" num_envs="$worlds" \
        agent.max_iterations=1000000 agent.max_minutes="$mins" agent.save_interval=25 \
        hydra.run.dir="$runs/$name" "${cont[@]}" ${LONG_ARGS:-} "$@"
}
long_run dense dense "$minutes" &
p1=$!
long_run ours ours "$minutes" predictor=tiny &
p2=$!
long_run task task "$task_minutes" &
p3=$!
pids=()
if [ -n "${EXTRA:-}" ]; then
    IFS='|' read -r -a extra <<< "$EXTRA"
    for spec in "${extra[@]}"; do
        name=${spec%%=*}; rest=${spec#*=}; rew=${rest%% *}; over=${rest#"$rew"}
        # shellcheck disable=SC2086  # the overrides are meant to split on spaces
        long_run "$name" "$rew" "$minutes" $over &
        pids+=("$!")
    done
fi
wait $p1 $p2 $p3 "${pids[@]}"
log "done"
