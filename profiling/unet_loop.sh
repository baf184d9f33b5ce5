#!/usr/bin/env bash
# The U-Net stage on the paper system (issue 4, experiment 2 in short), per guide-star magnitude: a
# random-command dataset, a U-Net trained on it, then linear+U-Net in closed loop with a 2-D gain
# scan (g_nl x g_lin) over the three r0 and the best pair on 5 fresh seeds: the same evaluation seeds
# as the linear baseline table (profiling/results/baseline_linear_h100.md), so the two compare directly.
# Usage: bash profiling/unet_loop.sh STREHL_BINARY OUT_DIR [SAMPLES] [EPOCHS] [MAGNITUDES]
set -euo pipefail
BIN=$1
OUT=$2
SAMPLES=${3:-100000}
EPOCHS=${4:-10}
MAGNITUDES=${5:-"9 0"}
DATA=${DATA_DIR:-/tmp/strehl-unet-data}
mkdir -p "$OUT"
for m in $MAGNITUDES; do
  config=configs/paper/m${m}_r12.yaml
  "$BIN" dataset $config --size "$SAMPLES" --float16 --out "$DATA" 2>&1 | grep -v "ETA" | tee "$OUT/m$m-dataset.log"
  "$BIN" train-unet $config --data "$DATA" --epochs "$EPOCHS" --out "$OUT/m$m-unet" 2>&1 | grep -v "ETA" \
    | tee "$OUT/m$m-train.log"
  "$BIN" scan-gain $config --controller unet+linear --set control.unet="$OUT/m$m-unet" \
    --vary r0=0.08,0.12,0.16 --nl-gains 0.3,0.5,0.7 --gains 0.2,0.3,0.4 --seeds 3 --frames 1000 --eval-seeds 5 \
    --out "$OUT/m$m-scan" 2>&1 | grep -v "^run " | tee "$OUT/m$m-scan.log"
  rm -rf "$DATA"
done
