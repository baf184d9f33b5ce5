#!/usr/bin/env bash
# Experiments 1 and 2 of SPEC.md section 6 for one guide-star magnitude on the paper system: the
# random-command dataset, a U-Net trained on it (TF32 convolutions, early stopping or a time budget,
# the best-eval checkpoint kept), the open-loop reconstruction accuracy (eval-reconstruction), and the
# closed loop with optimised gains for U-Net alone (g_nl scan) and linear + U-Net (g_nl x g_lin scan),
# 3 scan seeds x 1000 frames per r0, then the best gains on 5 fresh seeds: loop.seed + 1000 + s, the
# evaluation seeds of the linear baseline (results/baseline_linear_h100.md), so the rows compare.
# Usage: bash profiling/unet_experiments.sh STREHL_BINARY OUT_DIR MAGNITUDE [SAMPLES] [TRAIN_MINUTES]
set -euo pipefail
BIN=$1
OUT=$2
m=$3
SAMPLES=${4:-200000}
MINUTES=${5:-5}
DATA=${DATA_DIR:-/tmp/strehl-unet-data-m$m}
config=configs/paper/m${m}_r12.yaml
unet=$OUT/m$m-unet
mkdir -p "$OUT"
quiet() { grep -v -E "ETA|^run " || true; }
"$BIN" dataset $config --size "$SAMPLES" --float16 --out "$DATA" 2>&1 | quiet | tee "$OUT/m$m-dataset.log"
"$BIN" train-unet $config --data "$DATA" --set unet.math=tf32 --max-minutes "$MINUTES" --out "$unet" 2>&1 | quiet \
  | tee "$OUT/m$m-train.log"
rm -rf "$DATA"
"$BIN" eval-reconstruction $config --unet "$unet" --out "$OUT/m$m-accuracy" 2>&1 | quiet | tee "$OUT/m$m-accuracy.log"
"$BIN" scan-gain $config --controller unet --set control.unet="$unet" --vary r0=0.08,0.12,0.16 \
  --nl-gains 0.3,0.5,0.7,0.9,0.99 --seeds 3 --frames 1000 --eval-seeds 5 --out "$OUT/m$m-scan-unet" 2>&1 | quiet \
  | tee "$OUT/m$m-scan-unet.log"
"$BIN" scan-gain $config --controller unet+linear --set control.unet="$unet" --vary r0=0.08,0.12,0.16 \
  --nl-gains 0.3,0.5,0.7 --gains 0.2,0.4,0.6,0.8,0.99 --seeds 3 --frames 1000 --eval-seeds 5 \
  --out "$OUT/m$m-scan-unet+linear" 2>&1 | quiet | tee "$OUT/m$m-scan-unet+linear.log"
