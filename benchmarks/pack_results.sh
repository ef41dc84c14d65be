#!/usr/bin/env bash
# Pack a burst's results and run folders into one archive for the trip back from the GPU machine:
# everything but the older checkpoints (each run keeps its newest model_<it>.pt, which is what
# resume and trackrl.play read).
#
#   bash benchmarks/pack_results.sh OUT.tgz DIR...
set -euo pipefail
out=${1:?usage: pack_results.sh OUT.tgz DIR...}; shift
skip=$(mktemp)
for d in "$@"; do
    [ -d "$d" ] || continue
    find "$d" -name 'model_*.pt' -printf '%h\n' | sort -u | while read -r run; do
        ls "$run"/model_*.pt | sed -E 's/.*model_([0-9]+)\.pt$/\1 &/' | sort -n | head -n -1 | cut -d' ' -f2-
    done
done > "$skip"
tar czf "$out.tmp" --exclude-from="$skip" --exclude='*.tmp' "$@" 2>/dev/null || true
mv "$out.tmp" "$out"
rm -f "$skip"
