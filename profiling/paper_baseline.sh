#!/usr/bin/env bash
# The paper baseline table (issue 3): the linear integrator's gain scan over the six (M, r0) cases
# of the paper system, 12 gains x 5 seeds x 1000 frames each, then the best gain of each case on 5
# fresh seeds. One batched run per magnitude (6 x 12 x 5 = 360 paper-size envs do not fit one card;
# 180 do). The calibration is measured once and reused from the cache by the second run.
# Usage: bash profiling/paper_baseline.sh STREHL_BINARY OUT_DIR [extra scan-gain flags]
set -euo pipefail
BIN=$1
OUT=$2
shift 2
for m in 0 9; do
  "$BIN" scan-gain configs/paper/base.yaml --vary r0=0.08,0.12,0.16 --set wfs.magnitude=$m \
    --seeds 5 --frames 1000 --eval-seeds 5 --out "$OUT/m$m" "$@" 2>&1 | grep -v "^run " | tee "$OUT/m$m.log"
done
python3 "$(dirname "$0")/baseline_table.py" "$OUT/m0/best.csv" "$OUT/m9/best.csv" > "$OUT/baseline.md"
cat "$OUT/baseline.md"
