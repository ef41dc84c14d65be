#!/usr/bin/env bash
# Stage-2 variants trained side by side on one GPU, each its own process and cache key.
#
#   bash benchmarks/predictor_sweep.sh OUT_DIR [NAME=OVERRIDES ...]
#   bash benchmarks/predictor_sweep.sh /tmp/sweep base= nonoise=predictor.train.input_noise=0.0 \
#        data1k="source.generator.num_sequences=1000"
#
# Why side by side: the paper model trains at ~21 steps/s on an H200 at batch 64 (launch-bound; the
# card is mostly idle), so a few runs share one GPU at little cost each — one device call compares
# them. Overrides inside one NAME=... are separated by spaces (quote the argument). Each run's log
# ends with its evaluation table (one-step and drift errors in mm, with the constant-position and
# constant-velocity baselines on the same validation split); OUT_DIR/summary.txt collects them.
# Without arguments after OUT_DIR it runs the default comparison below.
set -uo pipefail
out=${1:?usage: predictor_sweep.sh OUT_DIR [NAME=OVERRIDES ...]}
shift
mkdir -p "$out"
if [ $# -eq 0 ]; then
    # the paper preset with best-validation selection; without input noise; on 5x the data (DexYCB
    # has ~1000 sequences, the synthetic default 200)
    set -- "base=" "nonoise=predictor.train.input_noise=0.0" "data1k=source.generator.num_sequences=1000"
fi
device=${DEVICE:-cuda}
pids=()
for spec in "$@"; do
    name=${spec%%=*}
    over=${spec#*=}
    # shellcheck disable=SC2086  # the overrides are meant to split on spaces
    python -m predictor.train device="$device" progress=false $over > "$out/$name.log" 2>&1 &
    pids+=("$!:$name")
    echo "[sweep] $name: $over (pid $!)"
done
: > "$out/summary.txt"
for entry in "${pids[@]}"; do
    pid=${entry%%:*}
    name=${entry#*:}
    wait "$pid"
    rc=$?
    {
        echo "== $name (rc=$rc)"
        grep -E "^\[predictor\] (weights of|no better|[0-9.]+ M params)" "$out/$name.log"
        grep -m1 -A9 "^one-step error" "$out/$name.log"
    } >> "$out/summary.txt"
done
cat "$out/summary.txt"
