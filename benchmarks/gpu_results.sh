#!/usr/bin/env bash
# The GPU figures of benchmarks/RESULTS.md in one detached run on one GPU:
#
#   t=0    stage-2 variants (predictor_sweep.sh) in the background    -- Π_h trained to guide
#          env speed table (compiles warp's kernels on a fresh machine) -- H100/H200 env rows
#   then   PPO reward=dense, reward=task and (once stage 2 is done) reward=ours side by side,
#          each NUM_ENVS worlds for MINUTES of learning                  -- success curves
#   last   the end-to-end breakdown (e2e_speed.py, random Π_h weights)  -- speed variants
#
#   bash benchmarks/gpu_results.sh RESULTS_DIR [MINUTES] [NUM_ENVS]
#   SKIP_SPEED=1 ...   no env table / e2e breakdown;   SKIP_PPO=1 ...   no PPO runs;  SKIP_E2E=1 ... no e2e
#   PPO_ARGS="k=v ..." extra overrides for every PPO run;  ENV_SIZES=1024,4096,16384 the env table's world counts
#   EXTRA_RUNS="NAME=REWARD k=v ...|..." more PPO runs beside dense and task (e.g. a diagnostic variant)
#   VARIANTS="base=|guide=predictor.train.input_noise=0.05 predictor.train.cloud_noise=0.01" ...
#                      the stage-2 variants (default: these two, guide with object_subsample=2 too)
#
# RESULTS_DIR gets progress.log (one line per phase, with times), one log per phase, gpu.txt, the
# stage-2 sweep (sweep/: logs, summary.txt, guidance.txt, chosen.txt) and the PPO run folders
# (run-<reward>/run.mcap with the per-iteration curves). The reward=ours run uses the stage-2
# variant with the best guidance score (predictor.guidance: the model's mean fingertip
# distance to the object at the human's grasp frame over the robot-like histories, H=20).
# The stage-1 artifact must be in $TRACKRL_ARTIFACTS (default outputs/artifacts) or stage 1 runs
# first (its synthetic generator then needs every YCB mesh). Speed phases overlap the stage-2
# training (launch-bound, a small share of the card); the PPO runs share the card with each other.
set -uo pipefail
res=${1:?usage: gpu_results.sh RESULTS_DIR [MINUTES] [NUM_ENVS]}
minutes=${2:-8}
worlds=${3:-16384}
mkdir -p "$res"
# shellcheck source=benchmarks/burst_lib.sh
source "$(dirname "$0")/burst_lib.sh"
start_burst

# stage-2 variants: NAME=OVERRIDES (space-separated overrides), variants separated by '|' in VARIANTS
if [ -n "${VARIANTS:-}" ]; then
    IFS='|' read -r -a sweep_args <<< "$VARIANTS"
else
    sweep_args=("base=" "guide=predictor.train.input_noise=0.05 predictor.train.cloud_noise=0.01 predictor.train.object_subsample=2")
fi
phase predictor bash benchmarks/predictor_sweep.sh "$res/sweep" "${sweep_args[@]}" &
pred=$!

# the env table (also compiles warp's kernels before the PPO runs build their envs); ENV_TABLE=0: only
# the compile (a 64-world pass), e.g. on a card whose rows RESULTS.md has already
if [ "${SKIP_SPEED:-0}" != 1 ] && [ "${ENV_TABLE:-1}" = 1 ]; then
    phase env_speed timeout 480 python benchmarks/env_speed.py --device cuda --num-envs "${ENV_SIZES:-1024,4096,16384}" \
        --tasks grasp_lift,cabinet --robots allegro,xhand,svh
else
    phase warm_kernels python benchmarks/env_speed.py --device cuda --num-envs 64 --steps 2 --warmup 2 \
        --tasks grasp_lift --robots allegro
fi
run_ppo() {  # run_ppo NAME REWARD EXTRA_OVERRIDES...: one PPO run, its log ppo_NAME, its folder run-NAME
    local name=$1 r=$2; shift 2
    # shellcheck disable=SC2086  # PPO_ARGS is meant to split on spaces
    phase "ppo_$name" python -m trackrl.run scale=gpu reward="$r" num_envs="$worlds" agent.max_minutes="$minutes" \
        agent.max_iterations=100000 hydra.run.dir="$res/run-$name" ${PPO_ARGS:-} "$@"
}
ppo() { run_ppo "$1" "$@"; }  # ppo REWARD EXTRA_OVERRIDES...: named after its reward
ppo dense &
p_dense=$!
ppo task &
p_task=$!
p_extra=()
if [ -n "${EXTRA_RUNS:-}" ]; then
    IFS='|' read -r -a extra_runs <<< "$EXTRA_RUNS"
    for spec in "${extra_runs[@]}"; do
        name=${spec%%=*}; rest=${spec#*=}; rew=${rest%% *}; over=${rest#"$rew"}
        # shellcheck disable=SC2086  # the overrides are meant to split on spaces
        run_ppo "$name" "$rew" $over &
        p_extra+=("$!")
    done
fi
wait $pred
python - "$res/sweep" <<'PY' >> "$res/progress.log" 2>&1
# the guidance table of every variant; the best one (lowest mean surf_mm at H=20, model) -> chosen.txt
import glob, json, os, re, sys
from trackrl_core.artifacts import Artifact
sweep = sys.argv[1]
rows = []
for logf in sorted(glob.glob(os.path.join(sweep, "*.log"))):
    m = re.findall(r"-> (\S+/predictor\.mcap)", open(logf).read())
    if not m:
        continue
    art = Artifact(m[-1])
    g = next(art.messages("/predictor/metrics"))["eval"].get("guidance") or {}
    surf = [by_h["20"]["model"]["surf_mm"] for by_h in g.get("table", {}).values() if "20" in by_h]
    rows.append((sum(surf) / len(surf) if surf else float("inf"), os.path.basename(logf)[:-4], m[-1]))
    with open(os.path.join(sweep, "guidance.txt"), "a") as f:
        f.write(f"== {rows[-1][1]}: mean surf_mm at H=20 = {rows[-1][0]:.1f}\n{json.dumps(g, indent=1)}\n")
rows.sort()
print("guidance (mean surf mm at H=20, lower is better):", [(n, round(s, 1)) for s, n, _ in rows])
if rows:
    open(os.path.join(sweep, "chosen.txt"), "w").write(rows[0][2])
PY
if [ -s "$res/sweep/chosen.txt" ]; then
    ppo ours reward.commands.pi_h.artifact="$(cat "$res/sweep/chosen.txt")"
else
    log "stage 2 produced no predictor: no reward=ours run"
fi
wait $p_dense $p_task "${p_extra[@]}"
if [ "${SKIP_SPEED:-0}" != 1 ] && [ "${SKIP_E2E:-0}" != 1 ]; then   # last: the card is idle again; a hang is cut off
    phase e2e_speed timeout 420 python benchmarks/e2e_speed.py --device cuda --num-envs "$worlds" --iterations 2 \
        --predictor random-paper --variants baseline,default,graph+prefetch,graph+prefetch+bf16 \
        --out "$res/e2e_speed.json" scale=gpu
fi
log "done"
