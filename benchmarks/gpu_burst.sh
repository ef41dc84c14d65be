#!/usr/bin/env bash
# One detached GPU burst: the CUDA test subset beside the learning runs' start, the learning runs
# side by side on the one card (they need the minutes), then the speed figures on the idle card.
#
#   bash benchmarks/gpu_burst.sh RESULTS_DIR RUNS_DIR MINUTES
#
#   phase cuda_tests    python -m pytest -m cuda tests (its log says what only a GPU can show)
#   phase ppo_<name>    one per RUNS entry "name=reward k=v ..." ("|" between entries), side by side:
#                       python -m trackrl.run scale=gpu reward=<reward> num_envs=$WORLDS ...
#                       agent.max_minutes=MINUTES hydra.run.dir=RUNS_DIR/<name> k=v ...; a folder that
#                       holds checkpoints is continued (resume=true: its newest model_<it>.pt, curves,
#                       RNG states)
#   phase stage2_paper  with PAPER_PI_H="k=v ...": the paper-size Π_h trained on the card beside the
#                       runs (python -m predictor.train device=cuda k=v ...), then the run ours_paper
#                       (reward=ours with that Π_h) for what is left of MINUTES
#   phase speed_<i>     after every run: each SPEED command ("|" between them), the card alone
#
#   WORLDS=4096  LONG_ARGS="k=v ..." (every run)  CUDA_TESTS=0 skips the tests
#
# RESULTS_DIR gets progress.log (a line per phase with its time), a log per phase and gpu.txt;
# benchmarks/pack_results.sh packs it with RUNS_DIR for the trip back (each run's newest checkpoint).
set -uo pipefail
res=${1:?usage: gpu_burst.sh RESULTS_DIR RUNS_DIR MINUTES}
runs=${2:?usage: gpu_burst.sh RESULTS_DIR RUNS_DIR MINUTES}
minutes=${3:?usage: gpu_burst.sh RESULTS_DIR RUNS_DIR MINUTES}
worlds=${WORLDS:-4096}
mkdir -p "$res" "$runs"
# shellcheck source=benchmarks/burst_lib.sh
source "$(dirname "$0")/burst_lib.sh"
start_burst
t_start=$SECONDS
pids=()
if [ "${CUDA_TESTS:-1}" != 0 ]; then
    phase cuda_tests timeout 900 python -m pytest -q -m cuda tests -p no:cacheprovider &
    pids+=("$!")
fi
long_run() {  # long_run NAME REWARD MINUTES K=V...: a new run, or the continuation of RUNS_DIR/NAME
    local name=$1 reward=$2 mins=$3; shift 3
    local cont=()
    compgen -G "$runs/$name/model_*.pt" > /dev/null && cont=(resume=true)
    # shellcheck disable=SC2086  # LONG_ARGS is meant to split on spaces
    phase "ppo_$name" python -m trackrl.run scale=gpu reward="$reward" num_envs="$worlds" \
        agent.max_iterations=1000000 agent.max_minutes="$mins" agent.save_interval=25 \
        hydra.run.dir="$runs/$name" "${cont[@]}" ${LONG_ARGS:-} "$@"
}
IFS='|' read -r -a specs <<< "${RUNS:-dense=dense|ours=ours predictor=tiny}"
for spec in "${specs[@]}"; do
    name=${spec%%=*}; rest=${spec#*=}; rew=${rest%% *}; over=${rest#"$rew"}
    # shellcheck disable=SC2086  # the overrides are meant to split on spaces
    long_run "$name" "$rew" "$minutes" $over &
    pids+=("$!")
done
if [ -n "${PAPER_PI_H:-}" ]; then
    (
        # shellcheck disable=SC2086
        phase stage2_paper python -m predictor.train device=cuda progress=false $PAPER_PI_H || exit 1
        left=$(python -c "print(max(1.0, $minutes - ($SECONDS - $t_start) / 60))")
        # shellcheck disable=SC2086
        long_run ours_paper ours "$left" $PAPER_PI_H
    ) &
    pids+=("$!")
fi
wait "${pids[@]}"
if [ -n "${SPEED:-}" ]; then
    IFS='|' read -r -a cmds <<< "$SPEED"
    i=0
    for cmd in "${cmds[@]}"; do
        i=$((i + 1))
        # shellcheck disable=SC2086  # each command is meant to split on spaces
        phase "speed_$i" timeout "${SPEED_TIMEOUT:-420}" $cmd
    done
fi
log "done"
