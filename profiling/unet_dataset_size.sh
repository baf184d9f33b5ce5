#!/usr/bin/env bash
# Experiment 3 of SPEC.md section 6, the dataset-size study, at one magnitude: per size a fresh
# random-command dataset, a U-Net trained on it with the same wall-time budget (TF32, early stopping
# when it comes first), its best eval loss, and linear + U-Net in closed loop at fixed gains (default
# the authors' g_nl 0.5, g_lin 0.3) for r0 0.08 / 0.12 / 0.16 on the 5 evaluation seeds of the tables.
# Usage: bash profiling/unet_dataset_size.sh STREHL_BINARY OUT_DIR MAGNITUDE "SIZES" [TRAIN_MINUTES] [G_NL] [G_LIN]
set -euo pipefail
BIN=$1
OUT=$2
m=$3
SIZES=$4
MINUTES=${5:-1.5}
G_NL=${6:-0.5}
G_LIN=${7:-0.3}
config=configs/paper/m${m}_r12.yaml
mkdir -p "$OUT"
quiet() { grep -v -E "ETA|^run " || true; }
echo "size,train_samples,epochs,best_eval_loss,r0_m,g_nl,g_lin,sr_le_mean,sr_le_std" > "$OUT/m$m-dataset-size.csv"
for n in $SIZES; do
  data=/tmp/strehl-size-$n
  "$BIN" dataset $config --size "$n" --float16 --out "$data" 2>&1 | quiet | tail -1
  "$BIN" train-unet $config --data "$data" --set unet.math=tf32 --max-minutes "$MINUTES" --out "$OUT/m$m-n$n-unet" 2>&1 \
    | quiet | tail -1 | tee "$OUT/m$m-n$n-train.log"
  rm -rf "$data"
  # 5 seeds at one gain pair, the evaluation seeds of the other tables (1234 + 1000 + s).
  "$BIN" scan-gain $config --controller unet+linear --set control.unet="$OUT/m$m-n$n-unet" --set loop.seed=2234 \
    --vary r0=0.08,0.12,0.16 --nl-gains "$G_NL" --gains "$G_LIN" --seeds 5 --frames 1000 --out "$OUT/m$m-n$n-loop" 2>&1 \
    | quiet > "$OUT/m$m-n$n-loop.log"
  epochs=$(($(wc -l < "$OUT/m$m-n$n-unet/metrics.csv") - 1))
  best=$(tail -1 "$OUT/m$m-n$n-unet/metrics.csv" | cut -d, -f5)
  train=$((n * 8 / 10))
  tail -n +2 "$OUT/m$m-n$n-loop/best.csv" | while IFS=, read -r _case r0 _mag _g _gtt _gnl _seeds mean std _rest; do
    echo "$n,$train,$epochs,$best,$r0,$G_NL,$G_LIN,$mean,$std" >> "$OUT/m$m-dataset-size.csv"
  done
  find "$OUT" \( -name "*.safetensors" -o -name "*.npy" -o -name "*.fits" \) -delete
done
cat "$OUT/m$m-dataset-size.csv"
