#!/usr/bin/env bash
# Run ON THE DEVICE machine (after profiling/build_for_device.sh here, carrying .devbuild and .bench):
# the whole test suite on the GPU, the simulator benchmark and the PyTorch baseline on the same card,
# logs under $OUT. Usage: bash profiling/device_run.sh [tests] [gpu-tests] [bench] [loop] [baseline]
# [stages] [torch] [quick] [run]   (default: tests bench torch)
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-/tmp/strehl-out}
mkdir -p "$OUT"
export LD_LIBRARY_PATH="$PWD/.devbuild/lib:/usr/local/cuda/lib64:${LD_LIBRARY_PATH:-}"
export STREHL_SOURCE_DIR="$PWD" STREHL_BINARY="$PWD/.devbuild/strehl"
steps=${*:-tests bench torch}
nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm,clocks.mem,power.draw,temperature.gpu --format=csv > "$OUT/gpu.txt" 2>&1
cat "$OUT/gpu.txt"
for step in $steps; do
  case $step in
    tests)
      .devbuild/strehl_tests --gtest_brief=1 2>&1 | tee "$OUT/tests.log" | tail -25 ;;
    bench)
      B=.devbuild/strehl
      $B bench sim --envs 1,8,64 --stages --out "$OUT/bench" 2>&1 | tee "$OUT/bench_sim.log"
      $B bench sim --envs 1,8,64 --stages --set science.window_px=128 2>&1 | tee -a "$OUT/bench_sim.log"
      $B bench sim --envs 1,8 --no-graph 2>&1 | tee -a "$OUT/bench_sim.log"
      $B bench sim --envs 1,8 --set wfs.propagation=full 2>&1 | tee -a "$OUT/bench_sim.log"
      $B bench sim configs/small.yaml --envs 1,64 2>&1 | tee -a "$OUT/bench_sim.log" ;;
    torch)
      PYTHONUNBUFFERED=1 python3 .bench/torch_anchor.py pwfs 2>&1 | tee "$OUT/torch_pwfs.log" ;;
    quick)  # the GPU paths changed since the last full run, and the headline benchmark
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:PyramidPruned.Gpu*' 2>&1 | tee "$OUT/tests.log" | tail -4
      .devbuild/strehl bench sim --envs 1,8,64 --stages --frames 100 --out "$OUT/bench" 2>&1 | tee "$OUT/bench_sim.log"
      .devbuild/strehl bench sim --envs 1,8 --frames 100 --set science.window_px=128 2>&1 | tee -a "$OUT/bench_sim.log" ;;
    gpu-tests)  # only the cases that run on the GPU (the CPU cases are what CI runs)
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:*Gpu*' 2>&1 | tee "$OUT/gpu_tests.log" | tail -25 ;;
    loop)  # closed loop vs open-loop frame, calibration time
      .devbuild/strehl bench loop --envs 1,8,64 --out "$OUT/bench" 2>&1 | tee "$OUT/bench_loop.log"
      .devbuild/strehl bench loop configs/small.yaml --envs 1,64 2>&1 | tee -a "$OUT/bench_loop.log" ;;
    baseline)  # the paper baseline table (profiling/results/baseline_linear_h100.md)
      mkdir -p "$OUT/baseline"
      STREHL_CACHE="$OUT/cache" bash profiling/paper_baseline.sh .devbuild/strehl "$OUT/baseline"
      rm -rf "$OUT/cache" "$OUT"/baseline/m*/eval/residual_opd.npy
      # Only a few files come back from the device: one archive of the whole table folder.
      tar czf "$OUT/baseline.tgz" -C "$OUT" baseline && rm -rf "$OUT/baseline" ;;
    stages)
      .devbuild/strehl bench sim --envs 1,64 --stages --frames 50 2>&1 | tee "$OUT/bench_stages.log" ;;
    run)
      .devbuild/strehl run --frames 2000 --envs 4 --out "$OUT/run" 2>&1 | tail -8 ;;
  esac
done
