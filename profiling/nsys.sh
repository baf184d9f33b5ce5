#!/usr/bin/env bash
# Nsight Systems timeline of one named benchmark, in one command: the CUDA API, kernels, cuBLAS and
# cuDNN calls and strehl's NVTX ranges ("loop frame", "env step", "controller update", "sac frame",
# "act", "reward and store", "sac updates", "sac update"), then the per-kernel and per-range summaries.
# Usage: bash profiling/nsys.sh BENCH [OUT_DIR] [-- extra strehl bench arguments]
#   BENCH: sim | loop | nn | sac (each with few timed runs: a timeline, not a figure).
#   e.g. bash profiling/nsys.sh sac runs/nsys -- --set sac.math=tf32
# Writes OUT_DIR/BENCH.nsys-rep (open it in nsys-ui), BENCH_kernels.csv, BENCH_nvtx.csv.
# Note: on the lent device machines nsys records but cannot make a report (profiling/README.md).
set -euo pipefail
cd "$(dirname "$0")/.."
BENCH=${1:?usage: nsys.sh sim|loop|nn|sac [OUT_DIR] [-- args]}
OUT=${2:-runs/nsys}
shift $(( $# >= 2 ? 2 : 1 ))
[ "${1:-}" = "--" ] && shift
BIN=${STREHL_BINARY:-$(ls -t build/strehl .devbuild/strehl build-*/strehl 2>/dev/null | head -1)}
[ -x "$BIN" ] || { echo "nsys.sh: no strehl binary (set STREHL_BINARY)" >&2; exit 2; }
NSYS=$(command -v nsys || ls /opt/nvidia/nsight-systems/*/bin/nsys /usr/local/cuda/bin/nsys \
  /opt/nvidia/nsight-compute/*/host/target-linux-x64/nsys 2>/dev/null | head -1 || true)
[ -n "$NSYS" ] || { echo "nsys.sh: Nsight Systems (nsys) not found" >&2; exit 2; }
case $BENCH in
  sim|loop) runs=(--frames 50 --warmup 10 --envs 1) ;;
  nn) runs=(--runs 200 --warmup 20 --train-steps 20) ;;
  sac) runs=(--runs 20 --warmup 5 --frames 20) ;;
  *) echo "nsys.sh: unknown benchmark '$BENCH' (allowed: sim, loop, nn, sac)" >&2; exit 2 ;;
esac
mkdir -p "$OUT"
"$NSYS" profile --trace=cuda,nvtx,cublas,cudnn --sample=none --cpuctxsw=none --force-overwrite=true \
  -o "$OUT/$BENCH" "$BIN" bench "$BENCH" "${runs[@]}" "$@"
"$NSYS" stats --report cuda_gpu_kern_sum --format csv --output "$OUT/${BENCH}_kernels" "$OUT/$BENCH.nsys-rep" >/dev/null
"$NSYS" stats --report nvtx_sum --format csv --output "$OUT/${BENCH}_nvtx" "$OUT/$BENCH.nsys-rep" >/dev/null
echo "nsys.sh: $OUT/$BENCH.nsys-rep, ${BENCH}_kernels_cuda_gpu_kern_sum.csv, ${BENCH}_nvtx_nvtx_sum.csv in $OUT"
