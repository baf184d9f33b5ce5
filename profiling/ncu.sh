#!/usr/bin/env bash
# Nsight Compute counters of the kernels inside one NVTX range of a named benchmark, in one command.
# Usage: bash profiling/ncu.sh BENCH [RANGE] [OUT_DIR] [-- extra strehl bench arguments]
#   BENCH: sim | loop | nn | sac | critical-path; RANGE: an NVTX range (default per bench: "loop frame", "sac update").
#   e.g. bash profiling/ncu.sh sac "sac update" runs/ncu -- --set sac.math=tf32
# Env: NCU_LAUNCHES (kernels profiled, default 200), NCU_FILTER (kernel names, below).
# Writes OUT_DIR/BENCH.ncu-rep (open it in ncu-ui) and BENCH.csv (per kernel: duration, DRAM and SM
# throughput, achieved occupancy). Few runs: ncu replays every kernel many times.
set -euo pipefail
cd "$(dirname "$0")/.."
BENCH=${1:?usage: ncu.sh sim|loop|nn|sac|critical-path [RANGE] [OUT_DIR] [-- args]}
case $BENCH in
  sim|loop) range="loop frame"; runs=(--frames 2 --warmup 2 --envs 1) ;;
  nn) range="controller update"; runs=(--runs 2 --warmup 2 --train-steps 1) ;;
  sac) range="sac update"; runs=(--runs 1 --warmup 1 --frames 1) ;;
  critical-path) range="critical path"; runs=(--runs 1 --warmup 3) ;;  # eager, then the graph's kernels
  *) echo "ncu.sh: unknown benchmark '$BENCH' (allowed: sim, loop, nn, sac, critical-path)" >&2; exit 2 ;;
esac
shift
if [ $# -gt 0 ] && [ "$1" != "--" ]; then range=$1; shift; fi
OUT=runs/ncu
if [ $# -gt 0 ] && [ "$1" != "--" ]; then OUT=$1; shift; fi
[ "${1:-}" = "--" ] && shift
BIN=${STREHL_BINARY:-$(ls -t build/strehl .devbuild/strehl build-*/strehl 2>/dev/null | head -1 || true)}  # ls fails on a missing one
[ -x "$BIN" ] || { echo "ncu.sh: no strehl binary (set STREHL_BINARY)" >&2; exit 2; }
command -v ncu >/dev/null || { echo "ncu.sh: Nsight Compute (ncu) not on the PATH" >&2; exit 2; }
mkdir -p "$OUT"
# --clock-control none: the card's own clocks, as the benchmarks run (ncu would lock them to base).
# NCU_FILTER (e.g. "regex:nhwc_|direct_conv"): only the kernels of those names, so that cuDNN's
# algorithm trials in the first update do not use up the launch count.
filter=(); [ -n "${NCU_FILTER:-}" ] && filter=(-k "$NCU_FILTER")
ncu --nvtx --nvtx-include "$range/" "${filter[@]}" --clock-control none --launch-count "${NCU_LAUNCHES:-200}" \
  --section SpeedOfLight --section Occupancy --force-overwrite -o "$OUT/$BENCH" \
  "$BIN" bench "$BENCH" "${runs[@]}" "$@"
ncu --import "$OUT/$BENCH.ncu-rep" --csv --page raw \
  --metrics gpu__time_duration.sum,dram__throughput.avg.pct_of_peak_sustained_elapsed,sm__throughput.avg.pct_of_peak_sustained_elapsed,sm__warps_active.avg.pct_of_peak_sustained_active \
  > "$OUT/$BENCH.csv"
echo "ncu.sh: $OUT/$BENCH.ncu-rep and $OUT/$BENCH.csv ($(($(wc -l < "$OUT/$BENCH.csv") - 2)) kernels in range '$range')"
