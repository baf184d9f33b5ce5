#!/usr/bin/env bash
# Experiment 4 of SPEC.md section 6 for one guide-star magnitude on the paper system: the U-Net trained
# as in unet_experiments.sh (random-command dataset, TF32, a time budget), then for each r0 one
# train-rl run of 3 agents beside their linear + U-Net integrators on the same turbulence seeds
# (--baseline), at the best gains of results/unet_experiments_h100.md. A U-Net checkpoint already in
# UNET_DIR (e.g. from an earlier call on the same warm machine) is reused.
# Usage: bash profiling/rl_experiments.sh STREHL_BINARY OUT_DIR MAGNITUDE "R0_LIST" [FRAMES] [EXPLORE]
#        e.g. rl_experiments.sh .devbuild/strehl out 9 "12" 20000 10000   (r0 0.12 m only)
# Env: UNET_DIR (default /tmp/strehl-rl-unet-m$M), SAMPLES (100000), UNET_MINUTES (4), SEEDS (3), SAC_MATH
# (fp32, the default; tf32 halves the update: PyTorch's cuDNN convolutions allow TF32 by default too),
# CHUNK_FRAMES (0: each case in one train-rl run; N: in parts of N frames, each going on from the last
# checkpoint with --resume into OUT_DIR/mM_rR/part_<end frame>, metrics.csv merged after each part; run
# again after a cut (a device call's time limit), it goes on from the last checkpoint it finds). Each
# part ends with --save-replay, so the next one samples the same replay as an uninterrupted run would
# (up to 7 GB an agent; only the last part's rings are kept on disk).
set -euo pipefail
BIN=$1
OUT=$2
m=$3
R0_LIST=$4
FRAMES=${5:-60000}
EXPLORE=${6:-$((FRAMES / 2))}
UNET=${UNET_DIR:-/tmp/strehl-rl-unet-m$m}
mkdir -p "$OUT"
quiet() { grep -v -E "ETA|^run " || true; }
if [ ! -f "$UNET/unet_best.safetensors" ]; then
  DATA=/tmp/strehl-rl-data-m$m
  "$BIN" dataset configs/paper/m${m}_r12.yaml --size "${SAMPLES:-100000}" --float16 --out "$DATA" 2>&1 | quiet \
    | tee "$OUT/m$m-dataset.log"
  "$BIN" train-unet configs/paper/m${m}_r12.yaml --data "$DATA" --set unet.math=tf32 \
    --max-minutes "${UNET_MINUTES:-4}" --out "$UNET" 2>&1 | quiet | tee "$OUT/m$m-train.log"
  rm -rf "$DATA"
fi
# Best (g_nl, g_lin) of linear + U-Net per case (results/unet_experiments_h100.md).
gains() {
  case $1 in
    9_8) echo "0.5 0.4" ;; 9_12) echo "0.5 0.4" ;; 9_16) echo "0.3 0.4" ;;
    0_8) echo "0.3 0.99" ;; 0_12) echo "0.3 0.8" ;; 0_16) echo "0.3 0.8" ;;
  esac
}
# One case: train-rl ARGS... up to FRAMES into DIR, whole or in parts of CHUNK_FRAMES.
run_case() {
  local dir=$1 log=$2; shift 2
  if [ "${CHUNK_FRAMES:-0}" -le 0 ]; then
    "$BIN" train-rl "$@" --frames "$FRAMES" --out "$dir" 2>&1 | quiet | tee "$log"
    return
  fi
  mkdir -p "$dir"
  while :; do
    local last="" at=0 p
    for p in $(ls -d "$dir"/part_* 2>/dev/null | sort); do  # part_<end frame, 6 digits>; a part cut before its
      if [ -f "$p/agents/progress.json" ]; then last=$p; else rm -rf "$p"; fi  # first checkpoint is dropped
    done
    [ -n "$last" ] && at=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['frame'])" "$last/agents/progress.json")
    [ "$at" -ge "$FRAMES" ] && break
    local end=$((at + CHUNK_FRAMES < FRAMES ? at + CHUNK_FRAMES : FRAMES))
    "$BIN" train-rl "$@" --frames "$end" --save-replay ${last:+--resume "$last"} --out "$dir/part_$(printf %06d "$end")" \
      2>&1 | quiet | tee -a "$log"
    [ -n "$last" ] && [ -f "$dir/part_$(printf %06d "$end")/agents/replay.json" ] && rm -f "$last"/agents/*replay_*.npy
    python3 profiling/merge_resumed_metrics.py $(ls -d "$dir"/part_* | sort) > "$dir/metrics.csv"
  done
}
for r in $R0_LIST; do
  read -r g_nl g_lin <<< "$(gains ${m}_$r)"
  run_case "$OUT/m${m}_r$r" "$OUT/m${m}_r$r.log" configs/paper/m${m}_r$r.yaml --set control.controller=unet+linear \
    --set control.unet="$UNET" --set control.gain_nl=$g_nl --set control.gain_hddm=$g_lin --set control.gain_tt=$g_lin \
    --seeds "${SEEDS:-3}" --baseline --set sac.explore_frames="$EXPLORE" --set sac.math="${SAC_MATH:-fp32}"
done
