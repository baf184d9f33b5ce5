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
# checkpoint with --resume into OUT_DIR/mM_rR/part_<its first frame - 1>, metrics.csv merged after each
# part; run again after a cut, it goes on from the last checkpoint it finds), CALL_MINUTES (the wall time
# of this invocation, e.g. 9.5 for a 10-min device call: each part gets train-rl --max-minutes for what
# is left, so it stops at a checkpoint instead of being cut, and the script exits 0 once the time is
# spent; run it again to go on). Each part ends with --save-replay and every checkpoint keeps the loop's
# state, so the parts join into the uninterrupted run (up to 7 GB of rings an agent; only the last
# part's are kept on disk).
set -euo pipefail
SCRIPT_START=$(date +%s)  # CALL_MINUTES counts from here (the U-Net's training included)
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
# One case: train-rl ARGS... up to FRAMES into DIR, whole or in parts (CHUNK_FRAMES and / or CALL_MINUTES).
run_case() {
  local dir=$1 log=$2; shift 2
  if [ "${CHUNK_FRAMES:-0}" -le 0 ] && [ -z "${CALL_MINUTES:-}" ]; then
    "$BIN" train-rl "$@" --frames "$FRAMES" --out "$dir" 2>&1 | quiet | tee "$log"
    return
  fi
  mkdir -p "$dir"
  while :; do
    local last="" at=0 p
    for p in $(ls -d "$dir"/part_* 2>/dev/null | sort); do  # part_<first frame - 1, 6 digits>; a part cut before
      if [ -f "$p/agents/progress.json" ]; then last=$p; else rm -rf "$p"; fi  # its first checkpoint is dropped
    done
    [ -n "$last" ] && at=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['frame'])" "$last/agents/progress.json")
    [ "$at" -ge "$FRAMES" ] && break
    local end=$FRAMES budget=()
    [ "${CHUNK_FRAMES:-0}" -gt 0 ] && end=$((at + CHUNK_FRAMES < FRAMES ? at + CHUNK_FRAMES : FRAMES))
    if [ -n "${CALL_MINUTES:-}" ]; then  # what is left of this call, less 2 min for the last window, the rings' write
      local left                         # (21 GB for 3 full rings) and what follows the script
      left=$(python3 -c "import sys; print(round(float(sys.argv[1]) - ($(date +%s) - $SCRIPT_START) / 60 - 2, 2))" "$CALL_MINUTES")
      if python3 -c "import sys; sys.exit(float(sys.argv[1]) >= 1)" "$left"; then
        echo "rl_experiments: $dir stays at frame $at of $FRAMES: this call's time (CALL_MINUTES=$CALL_MINUTES) is spent; run again to go on" | tee -a "$log"
        exit 0
      fi
      budget=(--max-minutes "$left")
    fi
    "$BIN" train-rl "$@" --frames "$end" --save-replay "${budget[@]}" ${last:+--resume "$last"} \
      --out "$dir/part_$(printf %06d "$at")" 2>&1 | quiet | tee -a "$log"
    [ -n "$last" ] && [ -f "$dir/part_$(printf %06d "$at")/agents/replay.json" ] && rm -f "$last"/agents/*replay_*.npy "$last"/agents/replay.json
    python3 profiling/merge_resumed_metrics.py $(ls -d "$dir"/part_* | sort) > "$dir/metrics.csv"
  done
}
for r in $R0_LIST; do
  read -r g_nl g_lin <<< "$(gains ${m}_$r)"
  run_case "$OUT/m${m}_r$r" "$OUT/m${m}_r$r.log" configs/paper/m${m}_r$r.yaml --set control.controller=unet+linear \
    --set control.unet="$UNET" --set control.gain_nl=$g_nl --set control.gain_hddm=$g_lin --set control.gain_tt=$g_lin \
    --seeds "${SEEDS:-3}" --baseline --set sac.explore_frames="$EXPLORE" --set sac.math="${SAC_MATH:-fp32}"
done
