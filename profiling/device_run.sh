#!/usr/bin/env bash
# Run ON THE DEVICE machine (after profiling/build_for_device.sh here, carrying .devstate/devbuild.tgz and .bench, unpacked by
# `tar xzf .devstate/devbuild.tgz` first):
# the whole test suite on the GPU, the simulator benchmark and the PyTorch baseline on the same card,
# logs under $OUT. Usage: bash profiling/device_run.sh [tests] [gpu-tests] [bench] [loop] [baseline]
# [nn] [unet-m9] [unet-m0] [size-m9] [sac] [rl-smoke] [rl-m9] [rl-m0] [rl-start] [rl-watch] [sac-quick] [check] [verify] [ncu] [ncu-now] [ncu-ours] [sac-switches] [ncu-implicit] [ncu-mma] [ncu-bf16] [profile-fp32] [timeline] [thin] [seeds] [conv] [next] [next-lean] [next-rest] [implicit-check] [resume-check] [fix-check] [bf16-cost] [check-lean] [critical-path] [default-check] [streamed-check] [policy-survey] [tiled-check] [wave-check] [stage-check] [check-48] [final-48] [last-48] [bn-check] [first-54] [final-53] [narrow-53] [final-52] [tiled-pdl-52] [ncu-52] [down0-51] [down-51] [tail-51] [check-50] [next-50] [last-50] [final-50] [mend-50] [check-49] [final-49] [last-49] [unet-cost] [ab-check] [workspace-check] [final-check] [l2-probe] [path-timeline] [path-check] [mma-check] [mma-detail] [tuned-check] [fork-check] [reproduce-quick] [unet-math] [fused-check] [agent-streams] [unet-gemm] [bench-nn] [stages] [torch] [quick] [run]   (default: tests bench torch)
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-/tmp/strehl-out}
mkdir -p "$OUT"
export LD_LIBRARY_PATH="$PWD/.devbuild/lib:/usr/local/cuda/lib64:${LD_LIBRARY_PATH:-}"
export STREHL_SOURCE_DIR="$PWD" STREHL_BINARY="$PWD/.devbuild/strehl"
steps=${*:-tests bench torch}
# One `bench critical-path` (1000 runs after 100), its CUDA-graph median line labelled with the switches it ran
# under, into critical_path.log. Usage: time_critical_path "STREHL_X=1 ..." [bench arguments]
time_critical_path() {
  local switches=$1; shift
  env $switches ${STREHL_BIN:-.devbuild}/strehl bench critical-path --runs 1000 --warmup 100 "$@" 2>&1 | grep graph \
    | sed "s|^|[critical path ${*:-at the defaults}, $switches] |" | tee -a "$OUT/critical_path.log"
}
# ncu of one critical path under switches $1 (every kernel, caches flushed), its one-repetition breakdown in $OUT/$2.md
# (head shown), the CSV as $OUT/$3.tgz. Usage: ncu_critical_path "STREHL_X=1" ncu_x_fp32 ncu_x
ncu_critical_path() {
  local switches=$1 name=$2 archive=$3
  env $switches bash profiling/ncu.sh critical-path "critical path" "$OUT/$name" 2>&1 | tail -1
  python3 profiling/ncu_breakdown.py "$OUT/$name/critical-path.csv" --kernels --over-us 0 \
    --end "integrate(const float *)::[lambda(long) (instance 2)" > "$OUT/$name.md" 2>&1; head -12 "$OUT/$name.md"
  find "$OUT" -name "*.ncu-rep" -delete
  (cd "$OUT" && tar czf "$archive.tgz" "$name" && rm -rf "$name")
}
# The cases of gtest filter $2 with switch $1 at 0 and at 1 (logs $OUT/$3_0.log and $OUT/$3_1.log).
tests_both_ways() {
  local switch=$1 filter=$2 log=$3 value
  for value in 0 1; do
    env "$switch=$value" .devbuild/strehl_tests --gtest_brief=1 --gtest_filter="$filter" 2>&1 \
      | tee "$OUT/${log}_$value.log" | tail -2
  done
}
# Every GPU case (with the SAC networks', the tiled kernel's and the loop inference's) under the switches given after
# the log's name ($OUT/$1). Usage: all_gpu_cases gpu_tests_x.log [STREHL_X=1 ...]
all_gpu_cases() {
  local log=$1; shift
  env "$@" .devbuild/strehl_tests --gtest_brief=1 \
    --gtest_filter='*Parity*:*Gpu*:SacNetworks*:nnTiledConv3x3*:nnTrainUNet.Loop*:nnStreamed*' 2>&1 \
    | grep -v "tuned gemm" | tee "$OUT/$log" | tail -3
}
# The critical path with switches $1 and $2 at 00, 10, 01 and 11 in fp32 (streamed), at 00 and 11 in bf16 streamed, and
# bf16 at the defaults, twice, interleaved.
time_switch_pair() {
  local a=$1 b=$2 run switches
  for run in 1 2; do
    for switches in "$a=0 $b=0" "$a=1 $b=0" "$a=0 $b=1" "$a=1 $b=1"; do
      time_critical_path "$switches" --set control.unet_math=fp32
    done
    for switches in "$a=0 $b=0" "$a=1 $b=1"; do
      time_critical_path "$switches" --set control.unet_math=bf16 --set control.unet_conv=streamed
    done
    time_critical_path "" --set control.unet_math=bf16
  done
}
# The critical path fp32 and bf16 by the previous build (.devstate/prev.tgz, unpacked into prev/; labelled $1) and by
# this one under each switch set given after it ("" for the defaults), twice, interleaved.
# Usage: time_beside_previous 52daeb4 "" "STREHL_X=0"
time_beside_previous() {
  local label=$1 run m switches; shift
  mkdir -p prev && tar xzf .devstate/prev.tgz -C prev
  for run in 1 2; do
    for m in fp32 bf16; do
      STREHL_BIN=prev/.devbuild time_critical_path "BUILD=$label" --set control.unet_math=$m
      for switches in "$@"; do time_critical_path "$switches" --set control.unet_math=$m; done
    done
  done
}
# The critical path at the defaults with switch $1 at 0 and at 1, fp32 and bf16, twice, interleaved.
time_path_both_ways() {
  local switch=$1 run m value
  for run in 1 2; do
    for m in fp32 bf16; do
      for value in 0 1; do time_critical_path "$switch=$value" --set control.unet_math=$m; done
    done
  done
}
# The critical path streamed with switch $1 at 0 and at 1, beside gemm (the baseline), fp32 and bf16, twice, interleaved.
time_streamed_both_ways() {
  local switch=$1 run m value
  for run in 1 2; do
    for m in fp32 bf16; do
      for value in 0 1; do
        time_critical_path "$switch=$value" --set control.unet_conv=streamed --set control.unet_math=$m
      done
      time_critical_path "" --set control.unet_conv=gemm --set control.unet_math=$m
    done
  done
}
[ "$steps" = help ] || { nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm,clocks.mem,power.draw,temperature.gpu \
  --format=csv > "$OUT/gpu.txt" 2>&1; cat "$OUT/gpu.txt"; }
for step in $steps; do
  case $step in
    help)  # every step with the comment at its case here
      awk '/^    [a-z0-9-]+\)/ { if (name) print name ": " text; name = $1; sub(/\)$/, "", name); text = $0;
             if (!sub(/^[^#]*# ?/, "", text)) text = ""; next }
           name && /^ +# / { line = $0; sub(/^ +# ?/, "", line); text = text " " line; next }
           name { print name ": " text; name = "" }' "$0" | fold -s -w 120 ;;
    tests)  # the whole test suite on the GPU machine
      .devbuild/strehl_tests --gtest_brief=1 2>&1 | tee "$OUT/tests.log" | tail -25 ;;
    bench)  # bench sim at B = 1, 8, 64 with its stages, with a 128 px science window, without graphs, full FFTs, small system
      B=.devbuild/strehl
      $B bench sim --envs 1,8,64 --stages --out "$OUT/bench" 2>&1 | tee "$OUT/bench_sim.log"
      $B bench sim --envs 1,8,64 --stages --set science.window_px=128 2>&1 | tee -a "$OUT/bench_sim.log"
      $B bench sim --envs 1,8 --no-graph 2>&1 | tee -a "$OUT/bench_sim.log"
      $B bench sim --envs 1,8 --set wfs.propagation=full 2>&1 | tee -a "$OUT/bench_sim.log"
      $B bench sim configs/small.yaml --envs 1,64 2>&1 | tee -a "$OUT/bench_sim.log" ;;
    torch)  # PyTorch's pyramid frame (torch_anchor.py pwfs), the baseline of bench sim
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
    nn)  # the U-Net path on the paper system: dataset speed, training speed, PyTorch's training step
      mkdir -p "$OUT/nn"
      export STREHL_CACHE="$OUT/cache"
      .devbuild/strehl dataset configs/paper/m9_r12.yaml --size 20000 --float16 --out /tmp/strehl-ds 2>&1 \
        | grep -v "^dataset .*ETA" | tee "$OUT/nn/dataset.log"
      cp /tmp/strehl-ds/info.json "$OUT/nn/dataset_info.json"
      .devbuild/strehl train-unet configs/paper/m9_r12.yaml --data /tmp/strehl-ds --epochs 3 --out "$OUT/nn/train" 2>&1 \
        | tail -6 | tee "$OUT/nn/train.log"
      rm -f "$OUT"/nn/train/*.safetensors
      PYTHONUNBUFFERED=1 python3 .bench/torch_anchor.py unet 2>&1 | tee "$OUT/nn/torch_unet.log"
      rm -rf "$OUT/cache" /tmp/strehl-ds
      unset STREHL_CACHE
      tar czf "$OUT/nn.tgz" -C "$OUT" nn && rm -rf "$OUT/nn" ;;
    unet-m9|unet-m0)  # experiments 1 and 2 for one magnitude (profiling/unet_experiments.sh)
      m=${step#unet-m}
      STREHL_CACHE="$OUT/cache" bash profiling/unet_experiments.sh .devbuild/strehl "$OUT/unet" $m ${UNET_SAMPLES:-200000} \
        ${UNET_MINUTES:-5}
      python3 profiling/unet_table.py profiling/results/baseline_linear_h100.csv "$OUT/unet" > "$OUT/unet/table.md" || true
      # What comes back must stay small: no checkpoints, PSFs or residual maps.
      rm -rf "$OUT/cache"
      find "$OUT/unet" \( -name "*.safetensors" -o -name "*.npy" -o -name "*.fits" \) -delete
      tar czf "$OUT/unet-m$m.tgz" -C "$OUT" unet && rm -rf "$OUT/unet" ;;
    size-m9)  # experiment 3, the dataset-size study (profiling/unet_dataset_size.sh)
      STREHL_CACHE="$OUT/cache" bash profiling/unet_dataset_size.sh .devbuild/strehl "$OUT/size" 9 \
        "${SIZE_LIST:-10000 50000 100000 200000}" ${SIZE_MINUTES:-1.25}
      rm -rf "$OUT/cache"
      tar czf "$OUT/size-m9.tgz" -C "$OUT" size && rm -rf "$OUT/size" ;;
    sac)  # the SAC pieces on the GPU: parity cases, bench sac (fp32, TF32, 3 agents), PyTorch's SAC update, same card
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:*Gpu*' 2>&1 | tail -4 | tee "$OUT/sac_tests.log"
      mkdir -p "$OUT/sac"
      export STREHL_CACHE="$OUT/cache"
      .devbuild/strehl bench sac --out "$OUT/sac/fp32" 2>&1 | tee "$OUT/sac/bench_sac.log"
      .devbuild/strehl bench sac --set sac.math=tf32 --out "$OUT/sac/tf32" 2>&1 | tee -a "$OUT/sac/bench_sac.log"
      .devbuild/strehl bench sac --agents 3 --runs 100 2>&1 | tail -1 | tee -a "$OUT/sac/bench_sac.log"
      .devbuild/strehl bench conv --out "$OUT/sac/conv" 2>&1 | tee "$OUT/sac/bench_conv.log"
      for m in fp32 tf32; do  # every convolution with measured (cudnnFind) algorithms
        STREHL_CUDNN_FIND=1 .devbuild/strehl bench sac --set sac.math=$m --runs 200 --frames 20 --out "$OUT/sac/find_$m" 2>&1 \
          | grep -E "SAC update|steps" | tee -a "$OUT/sac/bench_sac.log"
      done
      PYTHONUNBUFFERED=1 python3 .bench/torch_anchor.py sac 2>&1 | tee "$OUT/sac/torch_sac.log"
      rm -rf "$OUT/cache"
      unset STREHL_CACHE
      tar czf "$OUT/sac.tgz" -C "$OUT" sac && rm -rf "$OUT/sac" ;;
    rl-smoke)  # a short train-rl on the paper system (linear z, 3 seeds + baselines): frame time, curves
      STREHL_CACHE="$OUT/cache" .devbuild/strehl train-rl configs/paper/m9_r12.yaml --set control.controller=linear \
        --seeds 3 --baseline --frames ${RL_FRAMES:-5000} --set sac.explore_frames=${RL_EXPLORE:-4000} --out "$OUT/rl" 2>&1 \
        | grep -v ETA | tail -20
      rm -rf "$OUT/cache" "$OUT/rl/agents"
      tar czf "$OUT/rl-smoke.tgz" -C "$OUT" rl && rm -rf "$OUT/rl" ;;
    bf16-cost)  # sac.math bf16 against tf32 in closed loop on experiment 4's headline protocol (M 9, r0 0.12, U-Net +
                # linear z, 12k frames, SEEDS agents each, the same seeds): about 6 min with the U-Net of an earlier
                # rl-m9 on this warm machine, 3.5 min more without. (Linear z in 8k frames did not learn: rl_exp4_h100.md.)
                # COST_MATHS="tf32" then COST_MATHS="bf16" splits it over two calls on one warm machine (the runs stay
                # in .devstate; the table is made once both are there).
      for m in ${COST_MATHS:-tf32 bf16}; do
        SEEDS=${SEEDS:-2} SAC_MATH=$m UNET_DIR="$PWD/.devstate/unet-m9" STREHL_CACHE="$PWD/.devstate/cache" \
          bash profiling/rl_experiments.sh .devbuild/strehl ".devstate/bf16cost/$m" 9 12 ${RL_FRAMES:-12000} ${RL_EXPLORE:-6000} \
          | grep -E "^train-rl|frame ${RL_FRAMES:-12000}:"
        rm -rf ".devstate/bf16cost/$m"/*/agents
      done
      if [ -f .devstate/bf16cost/tf32/m9_r12/metrics.csv ] && [ -f .devstate/bf16cost/bf16/m9_r12/metrics.csv ]; then
        python3 profiling/rl_table.py "TF32=.devstate/bf16cost/tf32/m9_r12/metrics.csv" \
          "bf16=.devstate/bf16cost/bf16/m9_r12/metrics.csv" | tee .devstate/bf16cost/table.md
      fi
      tar czf "$OUT/bf16cost.tgz" --exclude="*.safetensors" --exclude="*.npy" --exclude="*.fits" -C .devstate bf16cost ;;
    rl-m9|rl-m0)  # experiment 4 for one magnitude (profiling/rl_experiments.sh), one r0 at a time; the U-Net stays in
                  # .devstate for later calls. The archive is rewritten after each r0, so a call that runs out of time
                  # still brings back the cases it finished. With CALL_MINUTES=9.3 (the paper's 60k frames of 3 seeds,
                  # 20 min, over 10-min calls): each case in parts that stop at a checkpoint before the call ends and
                  # go on by --resume with the replay rings and the loop's state (bit for bit on the CPU); calling
                  # again on the warm machine goes on (a cold one has lost .devstate: the case starts again).
      m=${step#rl-m}
      runs=()
      for r in ${RL_R0:-12}; do
        UNET_DIR="$PWD/.devstate/unet-m$m" STREHL_CACHE="$PWD/.devstate/cache" bash profiling/rl_experiments.sh \
          .devbuild/strehl .devstate/rl $m "$r" ${RL_FRAMES:-20000} ${RL_EXPLORE:-10000}
        runs+=("M$m, r0 $(printf '0.%02d' $((10#$r))) m=.devstate/rl/m${m}_r$r/metrics.csv")
        python3 profiling/rl_table.py "${runs[@]}" | tee .devstate/rl/table_m$m.md
        for py in python3 /usr/bin/python3; do  # the learning curves, where a python has matplotlib
          $py profiling/plots/rl_curves.py .devstate/rl/curves_m$m.png "Experiment 4, M $m" "${runs[@]}" 2>/dev/null && break
        done
        # The agents stay on the machine (for --resume while it is warm); only metrics and logs come back.
        tar czf "$OUT/rl-m$m.tgz" --exclude="*.safetensors" --exclude="*.npy" --exclude="*.fits" -C .devstate rl
      done ;;
    rl-start)  # experiment 4 (the rl-m$RL_M step, RL_M 9 by default, same settings) in a process session of its own
               # (setsid): it runs on after this call returns, until the machine goes back, so a 20-min case needs
               # no parts, replay rings on disk or resumes; later calls on the warm machine follow it with rl-watch
      mkdir -p .devstate/bg_out
      if [ -f .devstate/rl_bg.pid ] && [ ! -f .devstate/rl_bg.rc ] && kill -0 "$(cat .devstate/rl_bg.pid)" 2>/dev/null; then
        echo "rl-start: a background run goes on already (pid $(cat .devstate/rl_bg.pid)): follow it with rl-watch"; continue
      fi
      rm -f .devstate/rl_bg.rc
      setsid bash -c 'echo $$ > .devstate/rl_bg.pid; OUT="$PWD/.devstate/bg_out" bash profiling/device_run.sh "rl-m$1";
                      echo $? > .devstate/rl_bg.rc' _ "${RL_M:-9}" > .devstate/rl_bg.log 2>&1 < /dev/null &
      sleep 2; echo "rl-start: experiment 4 runs in the background as pid $(cat .devstate/rl_bg.pid)" ;;
    rl-watch)  # follow rl-start's process until it ends or this call has run WATCH_UNTIL seconds (570), then bring back
               # its log, the table and the metrics so far (the agents stay on the machine)
      while [ ! -f .devstate/rl_bg.rc ] && [ "$SECONDS" -lt "${WATCH_UNTIL:-570}" ]; do sleep 5; done
      if [ -f .devstate/rl_bg.rc ]; then echo "rl-watch: the background run ended, rc $(cat .devstate/rl_bg.rc)"
      else echo "rl-watch: the background run goes on (pid $(cat .devstate/rl_bg.pid 2>/dev/null))"; fi
      grep -v "ETA" .devstate/rl_bg.log | tail -6
      for f in .devstate/rl/m*_r*/metrics.csv; do [ -f "$f" ] && echo "$f: $(tail -n +2 "$f" | wc -l) rows, last frame $(tail -1 "$f" | cut -d, -f1)"; done
      cp .devstate/rl_bg.log "$OUT/" 2>/dev/null
      [ -d .devstate/rl ] && tar czf "$OUT/rl-watch.tgz" --exclude="*.safetensors" --exclude="*.npy" --exclude="*.fits" -C .devstate rl ;;
    unet-gemm)  # U-Net training on cuBLAS GEMMs (unet.conv: gemm) against cuDNN, fp32 and TF32, with its parity cases
                # and PyTorch's strict-fp32 training step in the same call (about 2 min)
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='nnParity.*' 2>&1 | tee "$OUT/gpu_tests_unet_gemm.log" | tail -4
      for m in fp32 tf32; do
        for c in cudnn gemm; do
          .devbuild/strehl bench nn --set unet.math=$m --set unet.conv=$c --train-steps 100 --runs 10 --warmup 2 2>&1 \
            | grep -E "bench nn|training step" | sed "s/^/[unet.math=$m unet.conv=$c] /" | tee -a "$OUT/bench_unet_gemm.log"
        done
      done
      PYTHONUNBUFFERED=1 python3 .bench/torch_anchor.py unet 2>&1 | tee -a "$OUT/bench_unet_gemm.log" ;;
    bench-nn)  # U-Net training step (fp32 and TF32) and batch-1 latency, with PyTorch's figures in the same call
      .devbuild/strehl bench nn 2>&1 | tee "$OUT/bench_nn.log"
      .devbuild/strehl bench nn --set unet.math=tf32 --runs 100 --warmup 10 2>&1 | tee -a "$OUT/bench_nn.log"
      for f in heuristic streamed; do  # the loop's batch-1 U-Net in the other formulations (control.unet_conv)
        .devbuild/strehl bench nn --set control.unet_conv=$f --train-steps 3 --runs 3000 --warmup 300 2>&1 | tail -4 | tee -a "$OUT/bench_nn.log"
      done
      PYTHONUNBUFFERED=1 python3 .bench/torch_anchor.py inf unet 2>&1 | tee -a "$OUT/bench_nn.log" ;;
    ncu)  # Nsight Compute counters of one SAC update (fp32 and TF32) and of the loop frame
      for m in fp32 tf32; do bash profiling/ncu.sh sac "sac update" "$OUT/ncu_$m" -- --set sac.math=$m 2>&1 | tail -2; done
      bash profiling/ncu.sh loop "loop frame" "$OUT/ncu_loop" 2>&1 | tail -2
      STREHL_CACHE="$PWD/.devstate/cache" bash profiling/ncu.sh critical-path "critical path" "$OUT/ncu_critical_path" 2>&1 | tail -2
      find "$OUT" -name "*.ncu-rep" -delete ;;
    ncu-now)  # per-kernel times of the current defaults: one TF32 SAC update, the fused critical path (gemm and streamed)
      NCU_LAUNCHES=${NCU_LAUNCHES:-1400} bash profiling/ncu.sh sac "sac update" "$OUT/ncu_sac_tf32" -- --set sac.math=tf32 2>&1 | tail -1
      for f in ${NCU_CP:-gemm streamed}; do
        STREHL_CACHE="$PWD/.devstate/cache" bash profiling/ncu.sh critical-path "critical path" "$OUT/ncu_cp_$f" -- \
          --set control.unet_conv=$f 2>&1 | tail -1
      done
      find "$OUT" -name "*.ncu-rep" -delete
      # Only a few files come back from a call: the CSVs as one archive.
      (cd "$OUT" && tar czf ncu.tgz ncu_sac_tf32 ncu_cp_* && rm -rf ncu_sac_tf32 ncu_cp_*) ;;
    sac-switches)  # the bf16 update with and without STREHL_TF32_HEADS and STREHL_PDL, after the heads' parity cases
                   # with the switch on (about 2 min; the same runs as in next-lean, for a call that has room for little)
      STREHL_TF32_HEADS=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='CoreParity.FftReductionGemm:SacParity.*' \
        2>&1 | tee "$OUT/gpu_tests_tf32_heads.log" | tail -4
      for pdl in 0 1; do
        for heads in 0 1; do
          STREHL_PDL=$pdl STREHL_TF32_HEADS=$heads .devbuild/strehl bench sac --set sac.math=bf16 --runs 100 --warmup 10 \
            --frames 10 2>&1 | grep -E "SAC update|frame" | sed "s/^/[bf16, TF32_HEADS=$heads PDL=$pdl] /" \
            | tee -a "$OUT/bench_sac.log"
        done
      done ;;
    ncu-implicit)  # per-kernel times of the critical path with the implicit U-Net and policy (STREHL_IMPLICIT_CONV=1),
                   # fp32 and bf16, with the per-class table of one repetition (about 2 min)
      for m in fp32 bf16; do
        STREHL_IMPLICIT_CONV=1 STREHL_CACHE="$PWD/.devstate/cache" bash profiling/ncu.sh critical-path "critical path" \
          "$OUT/ncu_implicit_$m" -- --set control.unet_conv=implicit --set control.unet_math=$m 2>&1 | tail -1
        python3 profiling/ncu_breakdown.py "$OUT/ncu_implicit_$m/critical-path.csv" --kernels --over-us 3 \
          --end "integrate(const float *)::[lambda(long) (instance 2)" 2>&1 | tee "$OUT/ncu_implicit_$m.md"
      done
      find "$OUT" -name "*.ncu-rep" -delete
      (cd "$OUT" && tar czf ncu_implicit.tgz ncu_implicit_*/ && rm -rf ncu_implicit_*/) ;;
    mma-detail)  # Nsight Compute's full sections (warp stalls, memory, occupancy) of the path's 11 tensor-core levels as
                 # text, and the first level's stalls by source line (about 2 min; mma-check runs their GPU cases)
      STREHL_IMPLICIT_MMA=1 STREHL_CACHE="$PWD/.devstate/cache" ncu --nvtx --nvtx-include "critical path/" \
        -k regex:implicit_mma_kernel --launch-count 11 --clock-control none --set full --import-source yes --force-overwrite \
        -o "$OUT/mma_detail" .devbuild/strehl bench critical-path --runs 1 --warmup 3 \
        --set control.unet_conv=implicit --set control.unet_math=bf16 > "$OUT/mma_detail.log" 2>&1
      ncu --import "$OUT/mma_detail.ncu-rep" --page details > "$OUT/mma_detail.txt" 2>&1
      # warp stalls by source line (the build has -lineinfo), first kernel: where a level's time goes
      ncu --import "$OUT/mma_detail.ncu-rep" --page source --csv --print-source cuda,sass --launch-count 1 \
        2>&1 | gzip > "$OUT/mma_source.csv.gz"
      rm -f "$OUT/mma_detail.ncu-rep"; grep -c "implicit_mma_kernel" "$OUT/mma_detail.txt" ;;
    ncu-mma)  # per-kernel times of the critical path with the bf16 implicit U-Net on tensor cores (STREHL_IMPLICIT_MMA=1),
              # with the per-class table of one repetition (about 1 min)
      STREHL_IMPLICIT_MMA=1 STREHL_CACHE="$PWD/.devstate/cache" bash profiling/ncu.sh critical-path "critical path" \
        "$OUT/ncu_mma" -- --set control.unet_conv=implicit --set control.unet_math=bf16 2>&1 | tail -1
      python3 profiling/ncu_breakdown.py "$OUT/ncu_mma/critical-path.csv" --kernels --over-us 1 \
        --end "integrate(const float *)::[lambda(long) (instance 2)" 2>&1 | tee "$OUT/ncu_mma.md"
      find "$OUT" -name "*.ncu-rep" -delete
      (cd "$OUT" && tar czf ncu_mma.tgz ncu_mma/ && rm -rf ncu_mma/) ;;
    ncu-ours)  # Nsight Compute of our own SAC kernels only (heads' NHWC products, direct convolution): TF32 update, critical path
      export STREHL_TAP_KERNELS=1 STREHL_DIRECT_CONV=1
      NCU_FILTER="regex:nhwc_|direct_conv|partial_totals" NCU_LAUNCHES=${NCU_LAUNCHES:-80} bash profiling/ncu.sh sac "sac update" \
        "$OUT/ncu_ours_sac" -- --set sac.math=tf32 2>&1 | tail -1
      NCU_FILTER="regex:direct_conv" NCU_LAUNCHES=12 STREHL_CACHE="$PWD/.devstate/cache" bash profiling/ncu.sh critical-path \
        "critical path" "$OUT/ncu_ours_cp" 2>&1 | tail -1
      find "$OUT" -name "*.ncu-rep" -delete
      (cd "$OUT" && tar czf ncu_ours.tgz ncu_ours_* && rm -rf ncu_ours_*) ;;
    next-lean)  # the most wanted part of next for a short call (about 7 min): the implicit convolution's GPU cases and
                # the critical path with it (U-Net; U-Net and policy with STREHL_IMPLICIT_CONV, STREHL_PDL 0 and 1) and
                # without it, fp32 and bf16; the policy's parity cases with it; the direct convolution's GPU case, the
                # critical path (gemm fp32) with and without it and with and without STREHL_PDL, the bf16 update with and
                # without STREHL_TF32_HEADS and STREHL_PDL, then every GPU case with STREHL_PDL=1
      export STREHL_CACHE="$PWD/.devstate/cache"
      # (the implicit and direct convolutions each in a process of its own: a fault there would end every case after it)
      STREHL_IMPLICIT_CONV=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='nnImplicitGpu.*' 2>&1 \
        | tee "$OUT/gpu_tests_implicit.log" | tail -4
      for m in fp32 bf16; do
        for f in gemm implicit; do time_critical_path "STREHL_PDL=0" --set control.unet_conv=$f --set control.unet_math=$m; done
        for pdl in 0 1; do
          time_critical_path "STREHL_PDL=$pdl STREHL_IMPLICIT_CONV=1" --set control.unet_conv=implicit --set control.unet_math=$m
        done
      done
      STREHL_IMPLICIT_CONV=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='SacParity.*:ClosedLoopParity.*:UNetLoopParity.*' \
        2>&1 | tee "$OUT/gpu_tests_implicit_policy.log" | tail -4
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='nnDirectConvGpu.*' 2>&1 | tee "$OUT/gpu_tests_direct_conv.log" | tail -4
      for pdl in 0 1; do
        for d in 0 1; do time_critical_path "STREHL_DIRECT_CONV=$d STREHL_PDL=$pdl"; done
        for heads in 0 1; do
          STREHL_PDL=$pdl STREHL_TF32_HEADS=$heads .devbuild/strehl bench sac --set sac.math=bf16 --runs 100 --warmup 10 \
            --frames 10 2>&1 | grep -E "switches|SAC update|frame" | sed "s/^/[bf16, TF32_HEADS=$heads PDL=$pdl] /" \
            | tee -a "$OUT/bench_sac.log"
        done
      done
      STREHL_PDL=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:*Gpu*:-nnDirectConvGpu.*' 2>&1 \
        | tee "$OUT/gpu_tests_pdl.log" | tail -6 ;;
    resume-check)  # the thirtieth session's exact resume on the GPU (about 1 min): the ring's save / restore cases,
                   # then train-rl on the small system, 60 frames whole against 40 (--save-replay) + a --resume to 60,
                   # 2 agents + baselines, heuristic cuDNN algorithms (measured ones may differ between processes)
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='ReplayRing*' 2>&1 | tee "$OUT/gpu_tests_replay.log" | tail -4
      small="configs/small.yaml --device cuda --cache $PWD/.devstate/cache --set sac.conv_algorithms=heuristic --seeds 2 --baseline --set loop.window_frames=20 --set sac.batch=16 --set sac.replay=64"
      rm -rf .devstate/resume && mkdir -p .devstate/resume
      .devbuild/strehl train-rl $small --frames 60 --out .devstate/resume/whole 2>&1 | tail -1
      .devbuild/strehl train-rl $small --frames 40 --save-replay --out .devstate/resume/first 2>&1 | tail -1
      .devbuild/strehl train-rl $small --frames 60 --resume .devstate/resume/first --out .devstate/resume/second 2>&1 \
        | grep -E "resuming|^train-rl:"
      python3 - .devstate/resume/whole/metrics.csv .devstate/resume/second/metrics.csv <<'PY' 2>&1 | tee "$OUT/resume_check.log"
import csv, sys
whole = [r for r in csv.DictReader(open(sys.argv[1])) if int(r["frame"]) > 40]
resumed = list(csv.DictReader(open(sys.argv[2])))
diff = [(r["frame"], r["role"], k) for r, w in zip(resumed, whole) for k in r if k not in ("update_ms", "window_wall_s") and r[k] != w[k]]
print(f"resume-check: {len(resumed)} resumed rows against {len(whole)}; differing cells: {len(diff)} {diff[:8]}")
PY
      ;;
    fix-check)  # after the twenty-ninth session's fixes (about 3 min): every GPU case at the defaults and with
                # STREHL_PDL=1; the implicit convolution's cases (the policy's too) plain and under compute-sanitizer;
                # the critical path of the implicit U-Net and policy beside gemm and streamed; the bf16 and tf32
                # updates at the defaults
      export STREHL_CACHE="$PWD/.devstate/cache"
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:*Gpu*' 2>&1 | tee "$OUT/gpu_tests.log" | tail -6
      STREHL_PDL=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:*Gpu*' 2>&1 | tee "$OUT/gpu_tests_pdl.log" | tail -4
      STREHL_IMPLICIT_CONV=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='nnImplicitGpu.*:UNetLoopParity.Implicit*' \
        2>&1 | tee "$OUT/gpu_tests_implicit.log" | grep -vE "Host Frame" | tail -12
      STREHL_IMPLICIT_CONV=1 timeout 240 /usr/local/cuda/bin/compute-sanitizer --print-limit 4 .devbuild/strehl_tests \
        --gtest_brief=1 --gtest_filter='nnImplicitGpu.UNet*:nnImplicitGpu.Policy*:UNetLoopParity.Implicit*' 2>&1 \
        | grep -vE "Host Frame" | tee "$OUT/sanitizer_implicit.log" | tail -8
      time_critical_path "STREHL_PDL=0" --set control.unet_conv=gemm --set control.unet_math=bf16
      time_critical_path "STREHL_PDL=0" --set control.unet_conv=streamed
      for m in fp32 bf16; do
        time_critical_path "STREHL_PDL=0 STREHL_IMPLICIT_CONV=1" --set control.unet_conv=implicit --set control.unet_math=$m
      done
      for m in bf16 tf32; do
        .devbuild/strehl bench sac --set sac.math=$m --runs 100 --warmup 10 --frames 10 2>&1 | grep -E "switches|SAC update|frame" \
          | sed "s/^/[$m, defaults] /" | tee -a "$OUT/bench_sac.log"
      done ;;
    implicit-check)  # the shortest check of the implicit convolution (about 3 min): its GPU cases, then the critical path
                     # (gemm; implicit U-Net; implicit U-Net and policy, fp32 and bf16) in one call
      export STREHL_CACHE="$PWD/.devstate/cache"
      STREHL_IMPLICIT_CONV=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='nnImplicitGpu.*:UNetLoopParity.Implicit*' \
        2>&1 | tee "$OUT/gpu_tests_implicit.log" | tail -4
      time_critical_path "STREHL_PDL=0"
      time_critical_path "STREHL_PDL=0" --set control.unet_conv=implicit
      for m in fp32 bf16; do
        time_critical_path "STREHL_PDL=0 STREHL_IMPLICIT_CONV=1" --set control.unet_conv=implicit --set control.unet_math=$m
      done ;;
    next)  # next-lean then next-rest, about 12 min: more than one call may take, so better as two calls on the warm machine
      bash "$0" next-lean next-rest ;;
    next-rest)  # the rest of the plan after next-lean (about 7 min, most wanted first): every GPU case with the defaults,
                # bench sac in TF32 and strict fp32 (with STREHL_TF32_HEADS=1 for TF32), 3 agents in bf16, the critical
                # path of the streamed and bf16 U-Nets with and without STREHL_DIRECT_CONV (STREHL_PDL=1), the TF32-heads
                # and direct-convolution parity cases, PyTorch's SAC on the same card, then ncu of one bf16 update
      export STREHL_CACHE="$PWD/.devstate/cache"
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:*Gpu*:-nnDirectConvGpu.*' 2>&1 | tee "$OUT/gpu_tests.log" | tail -6
      for heads in 0 1; do
        for m in tf32 fp32; do
          [ $heads = 1 ] && [ $m = fp32 ] && continue  # the switch acts only in tf32 and bf16
          STREHL_TF32_HEADS=$heads .devbuild/strehl bench sac --set sac.math=$m --runs 200 --warmup 20 --frames 20 2>&1 \
            | grep -E "switches|SAC update|enqueue|steps|frame" | sed "s/^/[$m, TF32_HEADS=$heads] /" | tee -a "$OUT/bench_sac.log"
        done
        STREHL_TF32_HEADS=$heads .devbuild/strehl bench sac --set sac.math=bf16 --agents 3 --runs 30 --warmup 5 --frames 30 2>&1 \
          | tail -1 | sed "s/^/[bf16, 3 agents, TF32_HEADS=$heads] /" | tee -a "$OUT/bench_sac.log"
      done
      for u in "unet_conv=streamed" "unet_math=bf16"; do
        for d in 0 1; do time_critical_path "STREHL_DIRECT_CONV=$d STREHL_PDL=1" --set control.$u; done
      done
      STREHL_TF32_HEADS=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='CoreParity.*:SacParity.*:nnParity.Bf16*' \
        2>&1 | tee "$OUT/gpu_tests_tf32_heads.log" | tail -4
      PYTHONUNBUFFERED=1 python3 .bench/torch_anchor.py sac 2>&1 | grep figure | tee "$OUT/torch_sac.log"
      STREHL_DIRECT_CONV=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='SacParity.*:SacTrainingGpu.*:ClosedLoopParity.*' \
        2>&1 | tee -a "$OUT/gpu_tests_direct_conv.log" | tail -4
      NCU_MATHS=bf16 bash "$0" ncu-bf16 ;;
    conv)  # each SAC layer shape alone on cuDNN: fp32 / TF32 / bf16, NCHW / NHWC, heuristic / measured (about 20 s)
      .devbuild/strehl bench conv --runs 30 --out "$OUT/conv" 2>&1 | tee "$OUT/bench_conv.log" | grep -E "bench|64->64|10->64|16->64" ;;
    profile-fp32)  # where the strict-fp32 update's time goes (about 4 min): ncu of one update (heuristic cuDNN algorithms,
                   # as ncu-bf16) with the per-class table of its last repetition, then an Nsight Systems timeline of
                   # `bench sac` (nsys wrote no report on gVisor machines; Firecracker ones are untried)
      NCU_LAUNCHES=${NCU_LAUNCHES:-500} bash profiling/ncu.sh sac "sac update" "$OUT/ncu_sac_fp32" -- --set sac.math=fp32 \
        --set sac.conv_algorithms=heuristic 2>&1 | tail -1
      python3 profiling/ncu_breakdown.py "$OUT/ncu_sac_fp32/sac.csv" --end soft_update --kernels --over-us 50 2>&1 \
        | tee "$OUT/ncu_sac_fp32.md"
      for a in heuristic measured; do  # what the heuristic algorithms cost against the default's measured ones
        .devbuild/strehl bench sac --set sac.math=fp32 --set sac.conv_algorithms=$a --runs 100 --warmup 10 --frames 10 2>&1 \
          | grep "SAC update" | sed "s/^/[fp32, $a] /" | tee -a "$OUT/bench_sac_fp32.log"
      done
      timeout 120 bash profiling/nsys.sh sac "$OUT/nsys_sac" -- --set sac.math=bf16 2>&1 | tail -3 | tee "$OUT/nsys_try.log"
      find "$OUT" \( -name "*.ncu-rep" -o -name "*.qdstrm" \) -delete
      (cd "$OUT" && tar czf profile_fp32.tgz --exclude="*.nsys-rep" ncu_sac_fp32 nsys_sac 2>/dev/null; rm -rf ncu_sac_fp32 nsys_sac) ;;
    timeline)  # CUPTI timelines (bench --timeline, the stand-in for nsys; about 1 min): the tracer's GPU case, then the
               # training frame of 1 and 3 bf16 agents and 1 strict-fp32 agent, and the critical path (bf16 and fp32, with
               # the thirty-fourth session's evaluation-stream mend), each timeline.json and tables into $OUT/timelines.tgz
      # The toolkit's libcupti, else PyTorch's copy (STREHL_CUPTI overrides the tracer's own search)
      if [ -z "${STREHL_CUPTI:-}" ]; then
        for f in /usr/local/cuda/lib64/libcupti.so.13 /usr/local/cuda/extras/CUPTI/lib64/libcupti.so.13 \
                 /usr/local/cuda/targets/x86_64-linux/lib/libcupti.so.13 /opt/torch/.venv/lib/python3*/site-packages/nvidia/*/lib/libcupti.so.13; do
          [ -f "$f" ] && { export STREHL_CUPTI=$f; break; }
        done
      fi
      echo "STREHL_CUPTI=${STREHL_CUPTI:-unset, the tracer searches}" | tee "$OUT/gpu_tests_timeline.log"
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='TimelineGpu.*' 2>&1 | tee -a "$OUT/gpu_tests_timeline.log" | tail -4
      for c in bf16:1 bf16:3 fp32:1; do m=${c%:*} a=${c#*:}
        .devbuild/strehl bench sac --set sac.math=$m --agents $a --runs 20 --warmup 5 --frames 20 --timeline "$OUT/tl/sac_${m}_a$a" \
          2>&1 | grep -v "plan \|calibration" | tee -a "$OUT/timeline.log"
        { echo "## bench sac, $m, $a agent(s): 5 frames"; python3 profiling/timeline_breakdown.py "$OUT/tl/sac_${m}_a$a" --frames 5; } \
          2>&1 | tee -a "$OUT/timeline.md"
      done
      for m in bf16 fp32; do
        STREHL_CACHE="$PWD/.devstate/cache" .devbuild/strehl bench critical-path --set control.unet_math=$m --runs 1000 --warmup 100 \
          --timeline "$OUT/tl/path_$m" 2>&1 | grep -v "calibration" | tee -a "$OUT/timeline.log"
        { echo "## bench critical-path, U-Net $m: 30 frames"; python3 profiling/timeline_breakdown.py "$OUT/tl/path_$m" --frames 30; } \
          2>&1 | tee -a "$OUT/timeline.md"
      done
      (cd "$OUT" && tar czf timelines.tgz tl && rm -rf tl) ;;  # (few files come back from a call: one archive)
    ncu-bf16)  # per-kernel times of one SAC update, bf16 then TF32 (heuristic cuDNN algorithms: no cudnnFind trials,
               # the same update time within 1%: sac_speed.md section 10), about 2 min each
      for m in ${NCU_MATHS:-bf16 tf32}; do
        NCU_LAUNCHES=${NCU_LAUNCHES:-400} bash profiling/ncu.sh sac "sac update" "$OUT/ncu_sac_$m" -- --set sac.math=$m \
          --set sac.conv_algorithms=heuristic 2>&1 | tail -1
      done
      find "$OUT" -name "*.ncu-rep" -delete
      (cd "$OUT" && tar czf ncu_bf16.tgz ncu_sac_* && rm -rf ncu_sac_*) ;;
    check)  # one call after a change (about 3 min): the GPU cases (also with the switches of env_switch.h on),
            # bench sac (1 and 3 agents; TF32, fp32 and bf16), the critical path (gemm and streamed, fp32 and bf16), the switched-on
            # formulations beside them, PyTorch's SAC; with NCU=1 then ncu-now
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:*Gpu*' 2>&1 | tee "$OUT/gpu_tests.log" | tail -12
      # the same cases on the formulations still off by default (env_switch.h)
      STREHL_TAP_KERNELS=1 STREHL_DIRECT_CONV=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:*Gpu*' 2>&1 \
        | tee "$OUT/gpu_tests_switched_on.log" | tail -6
      export STREHL_CACHE="$PWD/.devstate/cache"
      for m in tf32 fp32; do
        .devbuild/strehl bench sac --set sac.math=$m --runs 200 --warmup 20 --frames 20 --out "$OUT/sac_$m" 2>&1 | grep -E "^bench|clocks|switches|SAC update|steps|plan|frame"
      done
      # Mixed precision (sac.math: bf16): the trunks on cuDNN's bf16 kernels, 1 and 3 agents
      .devbuild/strehl bench sac --set sac.math=bf16 --runs 200 --warmup 20 --frames 20 --out "$OUT/sac_bf16" 2>&1 \
        | grep -E "SAC update|steps|frame|plan" | sed "s/^/[bf16] /" | tee "$OUT/bf16.log"
      .devbuild/strehl bench sac --set sac.math=bf16 --agents 3 --runs 30 --warmup 5 --frames 30 2>&1 | tail -1 \
        | sed "s/^/[bf16, 3 agents, agent streams] /" | tee -a "$OUT/bf16.log"
      # (STREHL_FUSED_RELU=0 and sac.agent_streams=false were timed in the sixth session: sac_speed.md section 8)
      # The heads' NHWC products on our kernels instead of cuBLAS, same binary (STREHL_TAP_KERNELS=1):
      STREHL_TAP_KERNELS=1 .devbuild/strehl bench sac --set sac.math=tf32 --runs 200 --warmup 20 --frames 20 2>&1 \
        | grep -E "SAC update|steps|frame" | sed "s/^/[STREHL_TAP_KERNELS=1] /" | tee "$OUT/tap_kernels.log"
      .devbuild/strehl bench sac --set sac.math=tf32 --agents 3 --runs 30 --warmup 5 --frames 30 2>&1 | tail -1 \
        | sed "s/^/[3 agents, agent streams] /" | tee -a "$OUT/agent_streams.log"
      for spec in "gemm fp32" "streamed fp32" "gemm bf16"; do
        set -- $spec
        .devbuild/strehl bench critical-path --set control.unet_conv=$1 --set control.unet_math=$2 --runs 2000 --warmup 200 \
          --out "$OUT/critical_path_$1_$2" 2>&1 | grep -E "^bench|clocks|switches|graph" | sed "s/^/[$spec] /" | tee -a "$OUT/critical_path.log"
      done
      # The policy acting through the direct kernel instead of im2col + GEMM, same binary (STREHL_DIRECT_CONV=1):
      STREHL_DIRECT_CONV=1 .devbuild/strehl bench critical-path --runs 2000 --warmup 200 2>&1 | grep graph \
        | sed "s/^/[gemm fp32, STREHL_DIRECT_CONV=1] /" | tee -a "$OUT/critical_path.log"
      PYTHONUNBUFFERED=1 python3 .bench/torch_anchor.py sac 2>&1 | grep figure | tee "$OUT/torch_sac.log"
      unset STREHL_CACHE
      # (ncu-now did not finish in 400 s at build 09dd2a4: cudnnFind's trials; ncu-ours profiles our kernels only)
      [ "${NCU:-0}" = 1 ] && bash "$0" ncu-now
      (cd "$OUT" && tar czf check.tgz sac_* critical_path_* && rm -rf sac_* critical_path_*/) ;;
    check-lean)  # check's core when device time is short (about 2.5 min): the GPU cases, bench sac TF32 / bf16
                 # (1 and 3 agents) / TF32 with STREHL_TAP_KERNELS=1, the critical path with and without STREHL_DIRECT_CONV=1
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:*Gpu*' 2>&1 | tee "$OUT/gpu_tests.log" | tail -12
      export STREHL_CACHE="$PWD/.devstate/cache"
      for m in tf32 bf16; do
        .devbuild/strehl bench sac --set sac.math=$m --runs 100 --warmup 10 --frames 10 --out "$OUT/sac_$m" 2>&1 \
          | grep -E "^bench|clocks|switches|SAC update|steps|frame" | sed "s/^/[$m] /"
      done
      .devbuild/strehl bench sac --set sac.math=bf16 --agents 3 --runs 10 --warmup 3 --frames 20 2>&1 | tail -1 | sed "s/^/[bf16, 3 agents] /"
      STREHL_TAP_KERNELS=1 .devbuild/strehl bench sac --set sac.math=tf32 --runs 100 --warmup 10 --frames 5 2>&1 \
        | grep -E "SAC update" | sed "s/^/[tf32, STREHL_TAP_KERNELS=1] /"
      for d in 0 1; do time_critical_path "STREHL_DIRECT_CONV=$d"; done
      unset STREHL_CACHE
      (cd "$OUT" && tar czf check.tgz sac_* && rm -rf sac_*) ;;
    verify)  # after a change to the GPU paths (about 5 min): GPU tests, bench sac and critical-path at the defaults, PyTorch's SAC, a short train-rl
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:*Gpu*' 2>&1 | tee "$OUT/gpu_tests.log" | tail -12
      export STREHL_CACHE="$PWD/.devstate/cache"
      for m in fp32 tf32; do
        .devbuild/strehl bench sac --set sac.math=$m --runs 200 --warmup 20 --frames 20 --out "$OUT/sac_$m" 2>&1 | grep -E "SAC update|frame"
      done
      .devbuild/strehl bench sac --set sac.math=tf32 --agents 3 --runs 50 --warmup 5 --frames 20 2>&1 | tail -1
      PYTHONUNBUFFERED=1 python3 .bench/torch_anchor.py sac 2>&1 | grep figure | tee "$OUT/torch_sac.log"
      for f in gemm streamed; do for m in fp32 bf16; do  # the U-Net's GEMM formulations, policy in fp32
        .devbuild/strehl bench critical-path --set control.unet_conv=$f --set control.unet_math=$m --runs 3000 --warmup 300 \
          --out "$OUT/critical_path_${f}_$m" 2>&1 | grep -E "bench|eager|graph" | tee -a "$OUT/critical_path.log"
      done; done
      .devbuild/strehl train-rl configs/paper/m9_r12.yaml --set control.controller=linear --set sac.math=tf32 --seeds 3 --baseline \
        --frames ${RL_FRAMES:-1000} --set loop.window_frames=250 --set sac.explore_frames=500 --out "$OUT/rl" 2>&1 | grep -v ETA | tail -8
      rm -rf "$OUT/rl/agents" ;;
    sac-quick)  # the SAC update's speed after a change: GPU parity cases, bench sac (measured / heuristic algorithms), PyTorch
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='nnParity*:*Sac*Parity*:*Sac*Gpu*:*Critic*Gpu*:*Policy*Gpu*' 2>&1 | tail -4
      export STREHL_CACHE="$OUT/cache"
      for m in fp32 tf32; do
        .devbuild/strehl bench sac --set sac.math=$m --runs 300 --warmup 30 --frames 20 --out "$OUT/sac_$m" 2>&1 | grep -v calibration
      done
      .devbuild/strehl bench sac --set sac.conv_algorithms=heuristic --runs 200 --warmup 20 --frames 10 2>&1 | grep "SAC update"
      for m in tf32 fp32; do  # channels-last activations (sac.layout: nhwc)
        .devbuild/strehl bench sac --set sac.layout=nhwc --set sac.math=$m --runs 300 --warmup 30 --frames 20 --out "$OUT/sac_nhwc_$m" \
          2>&1 | grep -E "SAC update|steps|frame"
      done
      .devbuild/strehl bench sac --set sac.math=tf32 --agents 3 --runs 100 --warmup 10 --frames 20 2>&1 | tail -1
      .devbuild/strehl bench sac --set sac.layout=nhwc --set sac.math=tf32 --agents 3 --runs 100 --warmup 10 --frames 20 2>&1 | tail -1
      PYTHONUNBUFFERED=1 python3 .bench/torch_anchor.py sac 2>&1 | tee "$OUT/torch_sac.log"
      rm -rf "$OUT/cache"; unset STREHL_CACHE ;;
    default-check)  # the loop's defaults (about 2 min): the loop and formulation cases, the critical path at the
                    # defaults (fp32: streamed, control.unet_conv: auto) and with the bf16 U-Net (gemm), ncu of the fp32 one
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='UNetLoopParity.*:nnStreamed*:nnTrainUNet.LoopInference*' 2>&1 \
        | tee "$OUT/default_tests.log" | tail -3
      export STREHL_CACHE="$PWD/.devstate/cache"
      time_critical_path ""
      time_critical_path "" --set control.unet_math=bf16
      bash profiling/ncu.sh critical-path "critical path" "$OUT/ncu_default_fp32" 2>&1 | tail -1
      python3 profiling/ncu_breakdown.py "$OUT/ncu_default_fp32/critical-path.csv" --kernels --over-us 1 \
        --end "integrate(const float *)::[lambda(long) (instance 2)" 2>&1 | tee "$OUT/ncu_default_fp32.md" | head -12
      find "$OUT" -name "*.ncu-rep" -delete
      (cd "$OUT" && tar czf ncu_default.tgz ncu_default_fp32 && rm -rf ncu_default_fp32) ;;
    col2im-check)  # the concat reading the deeper level's columns (STREHL_CONCAT_COL2IM, nn/gathered_operand.h's Col2imImage;
                   # about 4 min): the U-Net, streamed, concat and loop cases with it at 0 and 1, the critical path streamed
                   # and gemm, fp32 and bf16, each both ways, twice, interleaved, then ncu of the fp32 default with it on
      tests_both_ways STREHL_CONCAT_COL2IM 'nnStreamed*:UNetLoopParity.*:nnTrainUNet.LoopInference*:nnUNetFused*:UNetSplit*' \
        col2im_tests
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2; do
        for m in fp32 bf16; do
          for conv in streamed gemm; do
            for v in 0 1; do
              time_critical_path "STREHL_CONCAT_COL2IM=$v" --set control.unet_conv=$conv --set control.unet_math=$m
            done
          done
        done
      done
      ncu_critical_path "STREHL_CONCAT_COL2IM=1" ncu_col2im_fp32 ncu_col2im ;;
    fold-check)  # the folded trunk and the split sums in one short call (about 2.5 min): the SAC, streamed, U-Net and loop cases
                 # with both switches at 1, then the critical path streamed fp32 (the default) with neither, each and both,
                 # and gemm bf16 with STREHL_FOLDED_TRUNK at 0 and 1, twice, interleaved
      STREHL_FOLDED_TRUNK=1 STREHL_CONCAT_SPLIT_SUMS=1 .devbuild/strehl_tests --gtest_brief=1 \
        --gtest_filter='SacParity.*:nnStreamed*:UNetLoopParity.*:nnTrainUNet.LoopInference*:nnUNetFused*' 2>&1 \
        | tee "$OUT/fold_tests.log" | tail -2
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2; do
        for switches in "STREHL_FOLDED_TRUNK=0 STREHL_CONCAT_SPLIT_SUMS=0" "STREHL_FOLDED_TRUNK=1 STREHL_CONCAT_SPLIT_SUMS=0" \
                        "STREHL_FOLDED_TRUNK=0 STREHL_CONCAT_SPLIT_SUMS=1" "STREHL_FOLDED_TRUNK=1 STREHL_CONCAT_SPLIT_SUMS=1"; do
          time_critical_path "$switches" --set control.unet_math=fp32
        done
        for v in 0 1; do time_critical_path "STREHL_FOLDED_TRUNK=$v" --set control.unet_math=bf16; done
      done ;;
    tiled-check)  # the policy's trunk and head by the tiled 3x3 kernel (STREHL_TILED_CONV3X3, nn/tiled_conv3x3.h) and
                  # dependent launches (STREHL_PDL; about 5 min): its cases, the SAC and loop cases with it at 0 and 1,
                  # the critical path fp32 and bf16 with neither, each and both, twice, interleaved, every GPU case with
                  # both on, the SAC update with PDL at 0 and 1, then ncu of the fp32 path with the tiled kernel
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='nnTiledConv3x3*' 2>&1 | tee "$OUT/tiled_tests.log" | tail -2
      tests_both_ways STREHL_TILED_CONV3X3 'SacParity.*:UNetLoopParity.*:SacNetworks*' tiled_sac_tests
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2; do
        for m in fp32 bf16; do
          for switches in "STREHL_TILED_CONV3X3=0 STREHL_PDL=0" "STREHL_TILED_CONV3X3=1 STREHL_PDL=0" \
                          "STREHL_TILED_CONV3X3=0 STREHL_PDL=1" "STREHL_TILED_CONV3X3=1 STREHL_PDL=1"; do
            time_critical_path "$switches" --set control.unet_math=$m
          done
        done
      done
      STREHL_TILED_CONV3X3=1 STREHL_PDL=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:*Gpu*' 2>&1 \
        | grep -v "tuned gemm" | tee "$OUT/gpu_tests_tiled_pdl.log" | tail -3
      for run in 1 2; do
        for pdl in 0 1; do
          STREHL_PDL=$pdl .devbuild/strehl bench sac --runs 100 --warmup 10 --frames 10 2>&1 | grep -E "SAC update|frame" \
            | sed "s/^/[PDL=$pdl] /" | tee -a "$OUT/sac_pdl.log"
        done
      done
      ncu_critical_path "STREHL_TILED_CONV3X3=1" ncu_tiled_fp32 ncu_tiled ;;
    workspace-check)  # cuBLAS handles with workspaces of their own (STREHL_CUBLAS_WORKSPACE; about 2 min): the loop and
                      # SAC cases with it, the critical path fp32 and bf16 both ways, twice, interleaved, the path's graph
                      # as Graphviz with it, and a CUPTI timeline of the fp32 path with it
      STREHL_CUBLAS_WORKSPACE=1 .devbuild/strehl_tests --gtest_brief=1 \
        --gtest_filter='UNetLoopParity.*:ClosedLoopParity*:SacParity.*:*Graph*' 2>&1 | tee "$OUT/workspace_tests.log" | tail -2
      export STREHL_CACHE="$PWD/.devstate/cache"
      time_path_both_ways STREHL_CUBLAS_WORKSPACE
      mkdir -p "$OUT/graphs" && STREHL_CUBLAS_WORKSPACE=1 STREHL_GRAPH_DOT="$OUT/graphs" .devbuild/strehl bench critical-path \
        --runs 20 --warmup 5 2>&1 | grep graph
      STREHL_CUBLAS_WORKSPACE=1 .devbuild/strehl bench critical-path --set control.unet_math=fp32 --runs 300 --warmup 50 \
        --timeline "$OUT/tl/path_fp32_workspace" 2>&1 | grep "timeline\|graph" | tee -a "$OUT/critical_path.log"
      (cd "$OUT" && tar czf timelines.tgz tl graphs && rm -rf tl graphs) ;;
    wave-check)  # the streamed product in one wave of blocks (STREHL_STREAMED_ONE_WAVE) and its weights prefetched into L2
                 # as a dependent launch (STREHL_STREAMED_PREFETCH; about 3 min): every GPU case with both, the critical
                 # path fp32 (streamed) with neither, each and both, bf16 streamed with neither and both beside gemm,
                 # twice, interleaved, then a timeline of the fp32 path with both. (Its first run also held the linear
                 # product to 8-32 SMs, cublasSetSmCountTarget, beside the U-Net: slower, removed.)
      both="STREHL_STREAMED_ONE_WAVE=1 STREHL_STREAMED_PREFETCH=1"
      all_gpu_cases gpu_tests_wave.log $both
      export STREHL_CACHE="$PWD/.devstate/cache"
      time_switch_pair STREHL_STREAMED_ONE_WAVE STREHL_STREAMED_PREFETCH
      env $both .devbuild/strehl bench critical-path --set control.unet_math=fp32 --runs 300 --warmup 50 \
        --timeline "$OUT/tl/path_fp32_wave" 2>&1 | grep "timeline\|graph" | tee -a "$OUT/critical_path.log"
      { echo "## fp32, $both: 30 frames"; python3 profiling/timeline_breakdown.py "$OUT/tl/path_fp32_wave" --frames 30; } \
        >> "$OUT/timeline_path.md" 2>&1
      (cd "$OUT" && tar czf timelines.tgz tl && rm -rf tl) ;;
    stage-check)  # the streamed product's staging with its loads ahead of its stores (STREHL_STREAMED_STAGE_AHEAD),
                  # products of up to 256 columns (STREHL_STREAMED_WIDE, the shallow levels too: removed after this run) and the linear product
                  # begun after the U-Net's deep levels (STREHL_LINEAR_MIDWAY; about 7 min): every GPU case with the
                  # first two, the streamed and loop cases with each alone, the loop cases with the third, the critical
                  # path fp32 (streamed) with neither, each and both, bf16 streamed with neither and both beside gemm,
                  # then fp32 and bf16 with the third at 0 and 1, twice, interleaved, then a timeline of the fp32 path
      both="STREHL_STREAMED_STAGE_AHEAD=1 STREHL_STREAMED_WIDE=1"
      all_gpu_cases gpu_tests_stage.log $both
      for one in "STREHL_STREAMED_STAGE_AHEAD=1 STREHL_STREAMED_WIDE=0" "STREHL_STREAMED_STAGE_AHEAD=0 STREHL_STREAMED_WIDE=1"; do
        env $one .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='nnStreamed*:UNetLoopParity.*:nnTrainUNet.LoopInference*' \
          2>&1 | tee -a "$OUT/stage_tests_each.log" | tail -2
      done
      STREHL_LINEAR_MIDWAY=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='UNetLoopParity.*:ClosedLoopParity*' 2>&1 \
        | tee "$OUT/midway_tests.log" | tail -2
      export STREHL_CACHE="$PWD/.devstate/cache"
      time_switch_pair STREHL_STREAMED_STAGE_AHEAD STREHL_STREAMED_WIDE
      for run in 1 2; do
        for m in fp32 bf16; do
          for v in 0 1; do time_critical_path "$both STREHL_LINEAR_MIDWAY=$v" --set control.unet_math=$m; done
        done
      done
      env $both STREHL_LINEAR_MIDWAY=1 .devbuild/strehl bench critical-path --set control.unet_math=fp32 --runs 300 --warmup 50 \
        --timeline "$OUT/tl/path_fp32_stage" 2>&1 | grep "timeline\|graph" | tee -a "$OUT/critical_path.log"
      (cd "$OUT" && tar czf timelines.tgz tl && rm -rf tl) ;;
    check-48)  # the forty-eighth session's defaults (about 6 min): every GPU case, the critical path fp32 and bf16 at the
               # defaults, with the staging one value at a time (STREHL_STREAMED_STAGE_AHEAD=0), the linear product at the
               # fork (STREHL_LINEAR_MIDWAY=0), the element passes as dependent launches (STREHL_PDL_ELEMENTWISE=1) and
               # every kernel so (STREHL_PDL=1), and bf16 streamed, twice, interleaved; ncu's details of the fp32 path's
               # streamed kernels (stall reasons, occupancy, memory); a timeline of the fp32 path, one replay listed
      all_gpu_cases gpu_tests_defaults.log
      STREHL_PDL_ELEMENTWISE=1 .devbuild/strehl_tests --gtest_brief=1 \
        --gtest_filter='nnStreamed*:UNetLoopParity.*:ClosedLoopParity*:SacParity.*:nnTrainUNet.LoopInference*' 2>&1 \
        | tee "$OUT/pdl_elementwise_tests.log" | tail -2
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2; do
        for m in fp32 bf16; do
          for switches in "" "STREHL_STREAMED_STAGE_AHEAD=0" "STREHL_LINEAR_MIDWAY=0" "STREHL_PDL_ELEMENTWISE=1" "STREHL_PDL=1"; do
            time_critical_path "$switches" --set control.unet_math=$m
          done
        done
        time_critical_path "" --set control.unet_math=bf16 --set control.unet_conv=streamed
      done
      ncu --nvtx --nvtx-include "critical path/" -k "regex:streamed_gemm_kernel" --clock-control none --launch-count 9 \
        --section SpeedOfLight --section Occupancy --section LaunchStats --section WarpStateStats --section SchedulerStats \
        --section MemoryWorkloadAnalysis --force-overwrite -o "$OUT/streamed" .devbuild/strehl bench critical-path \
        --runs 1 --warmup 3 --set control.unet_math=fp32 > "$OUT/ncu_streamed_run.log" 2>&1
      ncu --import "$OUT/streamed.ncu-rep" --page details > "$OUT/ncu_streamed_details.txt" 2>&1
      grep -E "streamed_gemm_kernel|Duration|Achieved Occupancy|Registers Per|Block Limit Reg|Stall|Warp Cycles Per Issued|Memory Throughput|DRAM Throughput|Issue Slots Busy|No Eligible|Waves Per SM|Grid Size" \
        "$OUT/ncu_streamed_details.txt" | head -150
      rm -f "$OUT/streamed.ncu-rep"
      .devbuild/strehl bench critical-path --set control.unet_math=fp32 --runs 300 --warmup 50 \
        --timeline "$OUT/tl/path_fp32" 2>&1 | grep "timeline\|graph" | tee -a "$OUT/critical_path.log"
      python3 profiling/timeline_breakdown.py "$OUT/tl/path_fp32" --frames 30 --replay 8 > "$OUT/timeline_path.md" 2>&1
      (cd "$OUT" && tar czf timelines.tgz tl && rm -rf tl) ;;
    final-48)  # the forty-eighth session's final defaults (about 5 min): every GPU case, the critical path fp32 at the
               # defaults, with the im2col stored before the streamed product (STREHL_STREAMED_GATHER_IM2COL=0) and with
               # the element passes as dependent launches (STREHL_PDL_ELEMENTWISE=1); bf16 (now streamed) at the
               # defaults, with the linear product at the fork (STREHL_LINEAR_MIDWAY=0), the two above, and gemm, twice,
               # interleaved; a timeline of the fp32 path, one replay listed
      all_gpu_cases gpu_tests_defaults.log
      STREHL_STREAMED_GATHER_IM2COL=0 .devbuild/strehl_tests --gtest_brief=1 \
        --gtest_filter='nnStreamed*:UNetLoopParity.*:nnUNetFused*' 2>&1 | tee "$OUT/stored_im2col_tests.log" | tail -2
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2; do
        for switches in "" "STREHL_STREAMED_GATHER_IM2COL=0" "STREHL_PDL_ELEMENTWISE=1"; do
          time_critical_path "$switches" --set control.unet_math=fp32
        done
        for switches in "" "STREHL_LINEAR_MIDWAY=0" "STREHL_STREAMED_GATHER_IM2COL=0" "STREHL_PDL_ELEMENTWISE=1"; do
          time_critical_path "$switches" --set control.unet_math=bf16
        done
        time_critical_path "" --set control.unet_math=bf16 --set control.unet_conv=gemm
      done
      .devbuild/strehl bench critical-path --set control.unet_math=fp32 --runs 300 --warmup 50 \
        --timeline "$OUT/tl/path_fp32" 2>&1 | grep "timeline\|graph" | tee -a "$OUT/critical_path.log"
      python3 profiling/timeline_breakdown.py "$OUT/tl/path_fp32" --frames 30 --replay 8 > "$OUT/timeline_path.md" 2>&1
      (cd "$OUT" && tar czf timelines.tgz tl && rm -rf tl) ;;
    last-48)  # the forty-eighth session's last defaults (about 4 min): every GPU case, the critical path fp32 and bf16 at
              # the defaults, with the element passes as plain launches (STREHL_PDL_ELEMENTWISE=0), and bf16 with the
              # im2col stored (STREHL_STREAMED_GATHER_IM2COL=0), twice, interleaved
      all_gpu_cases gpu_tests_defaults.log
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2; do
        for m in fp32 bf16; do
          for switches in "" "STREHL_PDL_ELEMENTWISE=0"; do time_critical_path "$switches" --set control.unet_math=$m; done
        done
        time_critical_path "STREHL_STREAMED_GATHER_IM2COL=0" --set control.unet_math=bf16
      done ;;
    bn-check)  # the fp32 im2col gather's BatchNorm constants read once a block (STREHL_STREAMED_BN_SHARED, in cf79c38;
               # reverted: ab-check found that build 35 us slower in fp32; about 3 min): every GPU case with it, then
               # the critical path fp32 and bf16 with it at 0 and 1, twice, interleaved
      all_gpu_cases gpu_tests_bn_shared.log STREHL_STREAMED_BN_SHARED=1
      export STREHL_CACHE="$PWD/.devstate/cache"
      time_path_both_ways STREHL_STREAMED_BN_SHARED ;;
    check-50)  # the fiftieth session's first call (about 7 min): the row-major products' and the loop's cases with the long-row
               # kernel off and on (STREHL_LONG_ROW_GEMV), every GPU case with it on; the critical path fp32 and bf16 with it
               # off and on and bf16 with the bf16 command matrix (control.linear_math: bf16), twice, interleaved; then
               # Nsight Compute's full sections and source-line stalls of the policy's tiled 3x3 kernels
      tests_both_ways STREHL_LONG_ROW_GEMV 'RowMajor*:ClosedLoop*' long_row
      all_gpu_cases gpu_tests_long_rows.log STREHL_LONG_ROW_GEMV=1
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2; do
        for switches in "STREHL_LONG_ROW_GEMV=0" "STREHL_LONG_ROW_GEMV=1"; do
          time_critical_path "$switches" --set control.unet_math=fp32
          time_critical_path "$switches" --set control.unet_math=bf16
        done
        time_critical_path "" --set control.unet_math=bf16 --set control.linear_math=bf16
      done
      ncu --nvtx --nvtx-include "critical path/" -k regex:tiled_conv3x3_kernel --launch-count 4 --clock-control none \
        --set full --import-source yes --force-overwrite -o "$OUT/tiled_detail" .devbuild/strehl bench critical-path \
        --runs 1 --warmup 3 > "$OUT/tiled_detail.log" 2>&1
      ncu --import "$OUT/tiled_detail.ncu-rep" --page details > "$OUT/tiled_detail.txt" 2>&1
      ncu --import "$OUT/tiled_detail.ncu-rep" --page source --csv --print-source cuda,sass 2>&1 | gzip > "$OUT/tiled_source.csv.gz"
      rm -f "$OUT/tiled_detail.ncu-rep"; grep -c "tiled_conv3x3_kernel" "$OUT/tiled_detail.txt" ;;
    next-50)  # the fiftieth session's second call (about 5 min): the critical path fp32 by cuBLAS and by the long-row kernel,
              # forked and on one stream (STREHL_FORKED_RECON=0), fp32 and bf16 with the bf16 command matrix, twice,
              # interleaved; the bf16 command matrix's Strehl cost (linear loop, M = 9, r0 0.08 and 0.12, 5 environments,
              # 2000 frames, the same seeds); then the policy's tiled kernels' warp stalls by SASS instruction
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2; do
        for switches in "STREHL_LONG_ROW_GEMV=0" "STREHL_LONG_ROW_GEMV=1 STREHL_FORKED_RECON=0" \
                        "STREHL_LONG_ROW_GEMV=0 STREHL_FORKED_RECON=0"; do
          time_critical_path "$switches" --set control.unet_math=fp32
        done
        time_critical_path "" --set control.unet_math=fp32 --set control.linear_math=bf16
        time_critical_path "STREHL_FORKED_RECON=0" --set control.unet_math=fp32 --set control.linear_math=bf16
        time_critical_path "" --set control.unet_math=bf16 --set control.linear_math=bf16
        time_critical_path "" --set control.unet_math=bf16
      done
      for r0 in 8 12; do
        for math in fp32 bf16; do
          .devbuild/strehl run configs/paper/m9_r$r0.yaml --set control.linear_math=$math --envs 5 --frames 2000 \
            --out "$OUT/linear_cost_r${r0}_$math" 2>&1 | grep -v ETA | tail -2 | sed "s|^|[m9_r$r0 $math] |" \
            | tee -a "$OUT/linear_cost.log"
          rm -f "$OUT/linear_cost_r${r0}_$math"/*.npy "$OUT/linear_cost_r${r0}_$math"/*.fits
        done
      done
      ncu --nvtx --nvtx-include "critical path/" -k regex:tiled_conv3x3_kernel --launch-count 4 --clock-control none \
        --section SourceCounters --section WarpStateStats --import-source yes --force-overwrite -o "$OUT/tiled_stalls" \
        .devbuild/strehl bench critical-path --runs 1 --warmup 3 > "$OUT/tiled_stalls.log" 2>&1
      ncu --import "$OUT/tiled_stalls.ncu-rep" --page source --csv --print-source sass 2>&1 | gzip > "$OUT/tiled_sass.csv.gz"
      rm -f "$OUT/tiled_stalls.ncu-rep"; zcat "$OUT/tiled_sass.csv.gz" | wc -l ;;
    last-50)  # the fiftieth session's third call (about 5 min): every GPU case; the critical path fp32 and bf16 by the previous
              # build (.devstate/prev.tgz: d07d396, the weights re-laid in shared memory) and by this one, and bf16 with the bf16
              # command matrix, twice, interleaved; Nsight Compute of the command matrix's products (cuBLAS fp32, the long-row
              # kernel fp32 and bf16: memory and warp stalls by SASS instruction) and of the tiled kernels' warp states
      all_gpu_cases gpu_tests_defaults.log
      export STREHL_CACHE="$PWD/.devstate/cache"
      time_beside_previous d07d396 ""
      for run in 1 2; do time_critical_path "" --set control.unet_math=bf16 --set control.linear_math=bf16; done
      for spec in "STREHL_LONG_ROW_GEMV=0 fp32 gemvx" "STREHL_LONG_ROW_GEMV=1 fp32 long_row" "STREHL_LONG_ROW_GEMV=0 bf16 long_row"; do
        set -- $spec
        env $1 ncu --nvtx --nvtx-include "critical path/" -k regex:$3 --launch-count 1 --clock-control none \
          --section SpeedOfLight --section MemoryWorkloadAnalysis --section WarpStateStats --section Occupancy \
          --section LaunchStats --section SourceCounters --import-source yes --force-overwrite -o "$OUT/cmat_$2_$3" \
          .devbuild/strehl bench critical-path --runs 1 --warmup 3 --set control.linear_math=$2 > "$OUT/cmat_$2_$3.log" 2>&1
        ncu --import "$OUT/cmat_$2_$3.ncu-rep" --page details > "$OUT/cmat_$2_$3.txt" 2>&1
        ncu --import "$OUT/cmat_$2_$3.ncu-rep" --page source --csv --print-source sass 2>&1 | gzip > "$OUT/cmat_$2_$3_sass.csv.gz"
        rm -f "$OUT/cmat_$2_$3.ncu-rep"; grep -m1 -A3 "Duration" "$OUT/cmat_$2_$3.txt"
      done
      ncu --nvtx --nvtx-include "critical path/" -k regex:tiled_conv3x3_kernel --launch-count 4 --clock-control none \
        --section SpeedOfLight --section WarpStateStats --section Occupancy --section LaunchStats --force-overwrite \
        -o "$OUT/tiled_now" .devbuild/strehl bench critical-path --runs 1 --warmup 3 > "$OUT/tiled_now.log" 2>&1
      ncu --import "$OUT/tiled_now.ncu-rep" --page details > "$OUT/tiled_now.txt" 2>&1
      rm -f "$OUT/tiled_now.ncu-rep"; grep "Duration\|Executed Instructions  " "$OUT/tiled_now.txt" ;;
    first-54)  # for the next session's first call (about 4 min; name nvidia-h100-x1 where one can be had): every GPU case at the
               # fifty-third session's defaults (the fp32 command matrix on 48 narrow blocks, not yet run as a default);
               # then twice, interleaved, the critical path fp32 at 0, 32, 48 and 64 linear blocks and the bf16 mode at the
               # defaults, by the previous build (.devstate/prev.tgz) and by this one
      all_gpu_cases gpu_tests_defaults.log
      export STREHL_CACHE="$PWD/.devstate/cache"
      mkdir -p prev && tar xzf .devstate/prev.tgz -C prev
      for run in 1 2; do
        STREHL_BIN=prev/.devbuild time_critical_path "BUILD=previous" --set control.unet_math=fp32
        for blocks in 0 32 48 64; do time_critical_path "STREHL_LINEAR_BLOCKS=$blocks" --set control.unet_math=fp32; done
        time_critical_path "" --set control.unet_math=fp32
        STREHL_BIN=prev/.devbuild time_critical_path "BUILD=previous" --set control.unet_math=bf16 --set control.linear_math=bf16
        time_critical_path "" --set control.unet_math=bf16 --set control.linear_math=bf16
      done ;;
    final-53)  # the fifty-third session's defaults (about 5 min): every GPU case; then twice, interleaved, the critical path
               # fp32 and in the bf16 mode (bf16 U-Net and command matrix) by the previous build (.devstate/prev.tgz,
               # 58e94d2), at this build's defaults and at 16, 24, 32 and 48 linear blocks (STREHL_LINEAR_BLOCKS)
      all_gpu_cases gpu_tests_defaults.log
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='RowMajorGemv*:Core*' 2>&1 | tail -1
      export STREHL_CACHE="$PWD/.devstate/cache"
      mkdir -p prev && tar xzf .devstate/prev.tgz -C prev
      for run in 1 2; do
        for mode in "--set control.unet_math=fp32" "--set control.unet_math=bf16 --set control.linear_math=bf16"; do
          STREHL_BIN=prev/.devbuild time_critical_path "BUILD=58e94d2" $mode
          for blocks in 0 16 24 32 48; do time_critical_path "STREHL_LINEAR_BLOCKS=$blocks" $mode; done
        done
      done ;;
    narrow-53)  # (as run, with STREHL_TILED_SHORT_HEAD and STREHL_STREAMED_DEEP_AHEAD, removed after it, and an im2col
                # refactor, reverted) the fifty-third session's four switches (about 3 min on an H200): the row-major GEMV cases; the loop and SAC cases with
                # STREHL_LINEAR_BLOCKS=8 (the narrow linear product); the tiled, SAC and loop cases with
                # STREHL_TILED_SHORT_HEAD=1; the streamed, U-Net and loop cases with STREHL_STREAMED_DEEP_AHEAD=1 and with
                # STREHL_STREAMED_TAP_STAGING=1. Then twice, interleaved, the critical path fp32 and in the bf16 mode (bf16
                # U-Net and command matrix): by the previous build (.devstate/prev.tgz, 58e94d2), at the defaults, at 8 and
                # 16 linear blocks, without the linear term (controller unet: what the product costs), and with each of the
                # other three switches on
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='RowMajorGemv*' 2>&1 | tee "$OUT/gpu_tests_gemv.log" | tail -2
      STREHL_LINEAR_BLOCKS=8 .devbuild/strehl_tests --gtest_brief=1 \
        --gtest_filter='SacParity*:SacAction*:*Loop*Parity*:nnTrainUNet.Loop*:SacTraining*' 2>&1 \
        | tee "$OUT/gpu_tests_narrow.log" | tail -2
      STREHL_TILED_SHORT_HEAD=1 .devbuild/strehl_tests --gtest_brief=1 \
        --gtest_filter='nnTiledConv3x3*:SacNetworks*:SacParity*:SacAction*:*Loop*Parity*:nnTrainUNet.Loop*' 2>&1 \
        | tee "$OUT/gpu_tests_short_head.log" | tail -2
      for switch in STREHL_STREAMED_DEEP_AHEAD STREHL_STREAMED_TAP_STAGING; do
        env $switch=1 .devbuild/strehl_tests --gtest_brief=1 \
          --gtest_filter='nnStreamed*:*UNet*Parity*:*Loop*Parity*:nnTrainUNet.Loop*' 2>&1 \
          | tee "$OUT/gpu_tests_$switch.log" | tail -2
      done
      export STREHL_CACHE="$PWD/.devstate/cache"
      mkdir -p prev && tar xzf .devstate/prev.tgz -C prev
      for run in 1 2; do
        for mode in "--set control.unet_math=fp32" "--set control.unet_math=bf16 --set control.linear_math=bf16"; do
          STREHL_BIN=prev/.devbuild time_critical_path "BUILD=58e94d2" $mode
          for blocks in 0 8 16; do time_critical_path "STREHL_LINEAR_BLOCKS=$blocks" $mode; done
          time_critical_path "" $mode --set control.controller=unet
          for switch in STREHL_TILED_SHORT_HEAD STREHL_STREAMED_DEEP_AHEAD STREHL_STREAMED_TAP_STAGING; do
            time_critical_path "$switch=1" $mode
          done
        done
      done ;;
    final-52)  # the fifty-second session's defaults (about 3 min): every GPU case; the critical path fp32 and bf16 by the
               # previous build (.devstate/prev.tgz, 96bd404) and by this one, twice, interleaved; the bf16 mode with the
               # bf16 command matrix, twice. (As run, it also timed STREHL_TILED_STRIDE24=0, the patch rows 16 apart: that
               # switch was removed after the call, the rows are now always 24 apart.)
      all_gpu_cases gpu_tests_defaults.log
      export STREHL_CACHE="$PWD/.devstate/cache"
      time_beside_previous 96bd404 ""
      for run in 1 2; do time_critical_path "" --set control.unet_math=bf16 --set control.linear_math=bf16; done ;;
    tiled-pdl-52)  # the tiled 3x3 kernel as a dependent launch (about 3 min): the tiled, SAC and loop cases with
                   # STREHL_TILED_PDL=1, then the critical path fp32 and bf16 with it off and on, twice, interleaved
      STREHL_TILED_PDL=1 .devbuild/strehl_tests --gtest_brief=1 \
        --gtest_filter='nnTiledConv3x3*:SacNetworks*:SacParity*:SacAction*:*Loop*Parity*:nnTrainUNet.Loop*' 2>&1 \
        | tee "$OUT/gpu_tests_tiled_pdl.log" | tail -2
      export STREHL_CACHE="$PWD/.devstate/cache"
      time_path_both_ways STREHL_TILED_PDL
      STREHL_TILED_MAX_SHARED=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='nnTiledConv3x3*:SacParity*' 2>&1 | tail -1
      time_path_both_ways STREHL_TILED_MAX_SHARED ;;
    ncu-52)  # Nsight Compute's full set on the fp32 path's policy (tiled 3x3) and deep U-Net (streamed) kernels, one
             # eager frame (about 2 min): $OUT/ncu_52_details.txt (warp stalls, memory, occupancy), the report as ncu_52.tgz
      STREHL_CACHE="$PWD/.devstate/cache" ncu --nvtx --nvtx-include "critical path/" -k "regex:tiled_conv3x3|streamed_gemm" \
        --clock-control none --launch-count 10 --set full --force-overwrite -o "$OUT/ncu_52" \
        .devbuild/strehl bench critical-path --runs 1 --warmup 1 --set control.unet_math=fp32 2>&1 | tail -2
      ncu --import "$OUT/ncu_52.ncu-rep" --page details > "$OUT/ncu_52_details.txt" 2>&1
      grep -c "Section: GPU Speed Of Light" "$OUT/ncu_52_details.txt"
      (cd "$OUT" && tar czf ncu_52.tgz ncu_52.ncu-rep && rm -f ncu_52.ncu-rep) ;;
    down0-51)  # the tiled down kernel for down.0 alone (about 3 min): its cases and the tiled 3x3 ones (the shared channel-
               # group helper), the SAC networks', the U-Net's, the loop's and the streamed cases with it on; the critical
               # path fp32 with it off and on, three times, interleaved
      STREHL_TILED_DOWN_CONV=1 .devbuild/strehl_tests --gtest_brief=1 \
        --gtest_filter='nnTiledDown*:nnTiledConv3x3*:SacNetworks*:SacParity*:*UNet*Parity*:*Loop*Parity*:nnStreamed*:nnTrainUNet.Loop*' 2>&1 \
        | tee "$OUT/gpu_tests_tiled_down.log" | tail -2
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2 3; do
        for switches in "STREHL_TILED_DOWN_CONV=0" "STREHL_TILED_DOWN_CONV=1"; do
          time_critical_path "$switches" --set control.unet_math=fp32
        done
      done ;;
    down-51)  # the fifty-first session's tiled down kernel (about 5 min): its cases, every GPU case at the defaults and with
              # STREHL_TILED_DOWN_CONV=1; the critical path fp32 with it off and on, twice, interleaved (the bf16 mode once
              # each: its levels are bf16, which the kernel does not take); a CUPTI timeline of the fp32 path with it on
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='nnTiledDownConv*' 2>&1 | tee "$OUT/tiled_down_tests.log" | tail -2
      all_gpu_cases gpu_tests_defaults.log
      all_gpu_cases gpu_tests_tiled_down.log STREHL_TILED_DOWN_CONV=1
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2; do
        for switches in "STREHL_TILED_DOWN_CONV=0" "STREHL_TILED_DOWN_CONV=1"; do
          time_critical_path "$switches" --set control.unet_math=fp32
        done
      done
      for switches in "STREHL_TILED_DOWN_CONV=0" "STREHL_TILED_DOWN_CONV=1"; do
        time_critical_path "$switches" --set control.unet_math=bf16 --set control.linear_math=bf16
      done
      STREHL_TILED_DOWN_CONV=1 .devbuild/strehl bench critical-path --set control.unet_math=fp32 --runs 300 --warmup 50 \
        --timeline "$OUT/tl/path_fp32" 2>&1 | grep "timeline\|graph" | tee -a "$OUT/critical_path.log"
      python3 profiling/timeline_breakdown.py "$OUT/tl/path_fp32" --frames 30 --replay 8 > "$OUT/timeline_path.md" 2>&1
      rm -rf "$OUT/tl" ;;
    tail-51)  # the fifty-first session's prefiltered integration (about 6 min): every GPU case; the critical path fp32 and the
              # bf16 mode (bf16 U-Net and command matrix) by the previous build (.devstate/prev.tgz: ca9f8cb) and by this
              # one, twice, interleaved; bench sac (one agent, fp32) by both; a CUPTI timeline of the fp32 path
      all_gpu_cases gpu_tests_defaults.log
      export STREHL_CACHE="$PWD/.devstate/cache"
      mkdir -p prev && tar xzf .devstate/prev.tgz -C prev
      for run in 1 2; do
        for bin in prev/.devbuild .devbuild; do
          STREHL_BIN=$bin time_critical_path "BUILD=$bin" --set control.unet_math=fp32
          STREHL_BIN=$bin time_critical_path "BUILD=$bin" --set control.unet_math=bf16 --set control.linear_math=bf16
        done
      done
      for bin in prev/.devbuild .devbuild; do
        $bin/strehl bench sac --agents 1 --runs 20 --warmup 5 --frames 20 2>&1 | grep -v "plan \|calibration" | tail -4 \
          | sed "s|^|[bench sac, $bin] |" | tee -a "$OUT/bench_sac.log"
      done
      .devbuild/strehl bench critical-path --set control.unet_math=fp32 --runs 300 --warmup 50 --timeline "$OUT/tl/path_fp32" \
        2>&1 | grep "timeline\|graph" | tee -a "$OUT/critical_path.log"
      for graph in 7 8 9 10; do
        python3 profiling/timeline_breakdown.py "$OUT/tl/path_fp32" --frames 30 --replay $graph > "$OUT/timeline_path_$graph.md" 2>&1
      done
      (cd "$OUT" && tar czf timelines.tgz tl && rm -rf tl) ;;
    final-50)  # the fiftieth session's last call (about 7 min): every GPU case, the loop's and the products' cases with the
               # long-row kernel on (dependent and plain launches, twice the loads in flight); the critical path fp32 by
               # cuBLAS and by the long-row kernel (plain launch; twice the loads; forked and on one stream), bf16 with the
               # fp32 command matrix and with the bf16 one (dependent and plain, twice the loads), twice, interleaved; ncu of
               # the long-row kernels with twice the loads in flight
      all_gpu_cases gpu_tests_defaults.log
      for switches in "STREHL_LONG_ROW_PDL=1" "STREHL_LONG_ROW_PDL=0 STREHL_LONG_ROW_DEEP=1"; do
        env STREHL_LONG_ROW_GEMV=1 $switches .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='RowMajor*:ClosedLoop*' \
          2>&1 | tee "$OUT/long_row_${switches// /_}.log" | tail -2
      done
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2; do
        for switches in "" "STREHL_LONG_ROW_GEMV=1 STREHL_LONG_ROW_PDL=0" "STREHL_LONG_ROW_GEMV=1 STREHL_LONG_ROW_PDL=0 STREHL_LONG_ROW_DEEP=1" \
                        "STREHL_LONG_ROW_GEMV=1 STREHL_LONG_ROW_PDL=0 STREHL_LONG_ROW_DEEP=1 STREHL_FORKED_RECON=0"; do
          time_critical_path "$switches" --set control.unet_math=fp32
        done
        time_critical_path "" --set control.unet_math=bf16
        for switches in "" "STREHL_LONG_ROW_DEEP=1" "STREHL_LONG_ROW_PDL=0 STREHL_LONG_ROW_DEEP=1"; do
          time_critical_path "$switches" --set control.unet_math=bf16 --set control.linear_math=bf16
        done
      done
      for m in fp32 bf16; do
        STREHL_LONG_ROW_GEMV=1 STREHL_LONG_ROW_DEEP=1 ncu --nvtx --nvtx-include "critical path/" -k regex:long_row \
          --launch-count 1 --clock-control none --section SpeedOfLight --section Occupancy --section WarpStateStats \
          .devbuild/strehl bench critical-path --runs 1 --warmup 3 --set control.linear_math=$m > "$OUT/long_row_deep_$m.txt" 2>&1
        grep "Duration\|DRAM Throughput\|Registers Per" "$OUT/long_row_deep_$m.txt" | sed "s|^|[$m, deep] |"
      done ;;
    mend-50)  # the fiftieth session's review mends (about 4 min): every GPU case, the row-major products' and the loop's
              # cases with the long-row kernel for fp32 too; the critical path fp32 and bf16 by the previous build
              # (.devstate/prev.tgz: 0e69588) and by this one, and the bf16 mode (bf16 command matrix), twice, interleaved
      all_gpu_cases gpu_tests_defaults.log
      STREHL_LONG_ROW_GEMV=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='RowMajor*:ClosedLoop*' 2>&1 \
        | tee "$OUT/gpu_tests_long_rows.log" | tail -2
      export STREHL_CACHE="$PWD/.devstate/cache"
      time_beside_previous 0e69588 ""
      for run in 1 2; do time_critical_path "" --set control.unet_math=bf16 --set control.linear_math=bf16; done ;;
    check-49)  # the forty-ninth session's changes (about 5 min): every GPU case at the defaults, the tiled kernel's, SAC's and
               # the loop's cases with 4-byte staging (STREHL_TILED_WIDE_COPIES=0) and cuBLAS's products
               # (STREHL_ROW_MAJOR_GEMV=0); the critical path fp32 and bf16 by the previous build (.devstate/prev.tgz) and
               # by this one at the defaults and with each switch off, twice, interleaved; then a CUPTI timeline of the
               # fp32 path at the defaults
      all_gpu_cases gpu_tests_defaults.log
      STREHL_TILED_WIDE_COPIES=0 STREHL_ROW_MAJOR_GEMV=0 .devbuild/strehl_tests --gtest_brief=1 \
        --gtest_filter='nnTiledConv3x3*:Sac*:*Loop*' 2>&1 | grep -v "tuned gemm" | tee "$OUT/gpu_tests_switches_off.log" | tail -2
      export STREHL_CACHE="$PWD/.devstate/cache"
      time_beside_previous prev "" "STREHL_TILED_WIDE_COPIES=0" "STREHL_ROW_MAJOR_GEMV=0"
      STREHL_CACHE="$PWD/.devstate/cache" .devbuild/strehl bench critical-path --set control.unet_math=fp32 --runs 300 \
        --warmup 50 --timeline "$OUT/tl/path_fp32" 2>&1 | grep "timeline\|graph" | tee -a "$OUT/critical_path.log"
      python3 profiling/timeline_breakdown.py "$OUT/tl/path_fp32" --frames 30 --replay 8 > "$OUT/timeline_path.md" 2>&1
      (cd "$OUT" && tar czf timelines.tgz tl && rm -rf tl) ;;
    final-49)  # the forty-ninth session's final build (about 5 min): every GPU case, the critical path fp32 and bf16 by the
               # session's first build (.devstate/prev.tgz: HEAD 52daeb4) and by this one at the defaults, without the
               # streamed product's prefetch (STREHL_STREAMED_PREFETCH=0) and with the element passes as plain launches
               # (STREHL_PDL_ELEMENTWISE=0), twice, interleaved; then bench nn and PyTorch's U-Net inference
      all_gpu_cases gpu_tests_defaults.log
      export STREHL_CACHE="$PWD/.devstate/cache"
      time_beside_previous 52daeb4 "" "STREHL_STREAMED_PREFETCH=0" "STREHL_PDL_ELEMENTWISE=0"
      .devbuild/strehl bench nn 2>&1 | tee "$OUT/bench_nn.log" | tail -12
      PYTHONUNBUFFERED=1 python3 .bench/torch_anchor.py inf unet 2>&1 | tee -a "$OUT/bench_nn.log" | tail -4 ;;
    last-49)  # the forty-ninth session's last check (about 3 min): every GPU case at the defaults, then the critical path fp32
              # and bf16 by HEAD 52daeb4's build (.devstate/prev.tgz) and by this one, twice, interleaved. (Its first run also
              # timed STREHL_GATHERED_GEMV, the U-Net's and the action map's gathers read inside the GEMV: 1-2 us slower,
              # removed; and ran the SAC cases again, 7 minutes: left out now.)
      all_gpu_cases gpu_tests_defaults.log
      export STREHL_CACHE="$PWD/.devstate/cache"
      time_beside_previous 52daeb4 "" ;;
    unet-cost)  # the closed-loop LE Strehl cost of the bf16 U-Net in the default (streamed) formulation (about 5 min): a
                # 30k-sample M = 9 dataset, a U-Net trained 2 minutes (TF32), then linear + U-Net at g_nl 0.5, g 0.4,
                # r0 0.12, 5 environments, 2000 frames, the same seeds, fp32 and bf16 (streamed) and bf16 gemm
      .devbuild/strehl dataset configs/paper/m9_r12.yaml --size 30000 --float16 --out .devstate/cost-data 2>&1 \
        | grep -v ETA | tail -2
      .devbuild/strehl train-unet configs/paper/m9_r12.yaml --data .devstate/cost-data --set unet.math=tf32 \
        --max-minutes 2 --out .devstate/cost-unet 2>&1 | grep -v ETA | tail -3
      cp .devstate/cost-unet/metrics.csv "$OUT/cost_unet_metrics.csv"
      for spec in "fp32 auto" "bf16 auto" "bf16 gemm"; do
        set -- $spec
        STREHL_CACHE="$PWD/.devstate/cache" .devbuild/strehl run configs/paper/m9_r12.yaml --set control.controller=unet+linear \
          --set control.unet=.devstate/cost-unet --set control.gain_nl=0.5 --set control.gain_hddm=0.4 \
          --set control.gain_tt=0.4 --set control.unet_math=$1 --set control.unet_conv=$2 --envs 5 --frames 2000 \
          --out "$OUT/unet_cost_$1_$2" 2>&1 | grep -v ETA | tail -2 | sed "s|^|[$1 $2] |" | tee -a "$OUT/unet_cost.log"
        rm -f "$OUT/unet_cost_$1_$2"/*.npy "$OUT/unet_cost_$1_$2"/*.fits
      done ;;
    ab-check)  # two builds on one machine (about 2 min): the critical path fp32 and bf16 by the previous build (carried as
               # .devstate/prev.tgz, unpacked into prev/) and by this one, and this one with STREHL_STREAMED_BN_SHARED=1,
               # twice, interleaved
      mkdir -p prev && tar xzf .devstate/prev.tgz -C prev
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2; do
        for m in fp32 bf16; do
          for bin in prev/.devbuild .devbuild; do STREHL_BIN=$bin time_critical_path "BUILD=$bin" --set control.unet_math=$m; done
          time_critical_path "BUILD=.devbuild STREHL_STREAMED_BN_SHARED=1" --set control.unet_math=$m
        done
      done ;;
    final-check)  # the forty-seventh session's defaults (about 3 min): every GPU case and the SAC networks' cases, the
                  # critical path fp32 and bf16 at the defaults and with the previous im2col (STREHL_IM2COL_FIXED_TAPS=0),
                  # twice, interleaved, then ncu of the fp32 path (every kernel)
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:*Gpu*:SacNetworks*:nnTiledConv3x3*' 2>&1 \
        | grep -v "tuned gemm" | tee "$OUT/gpu_tests_defaults.log" | tail -3
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2; do
        for m in fp32 bf16; do
          for switches in "STREHL_IM2COL_FIXED_TAPS=0" ""; do time_critical_path "$switches" --set control.unet_math=$m; done
        done
      done
      mkdir -p "$OUT/graphs" && STREHL_GRAPH_DOT="$OUT/graphs" .devbuild/strehl bench critical-path --runs 20 --warmup 5 \
        2>&1 | grep graph; (cd "$OUT" && tar czf graphs.tgz graphs && rm -rf graphs)  # the path's graph, as Graphviz
      ncu_critical_path "" ncu_defaults_fp32 ncu_defaults ;;
    l2-probe)  # whether the frame's weights can stay in L2 between frames (profiling/probes/l2_residency_probe.cu; about
               # 30 s): the card's L2 limits, whether a captured kernel keeps its stream's access policy window, and a
               # frame of weight streams the path's sizes with and without persisting windows
      nvcc -O3 -arch=sm_90 -std=c++17 -o "$OUT/l2_probe" profiling/probes/l2_residency_probe.cu 2>&1 | grep -v warning | head -5
      "$OUT/l2_probe" 2>&1 | tee "$OUT/l2_probe.log"; rm -f "$OUT/l2_probe" ;;
    path-timeline)  # CUPTI timelines of the critical path at the defaults, fp32 then bf16 (about 1 min): 30 frames each,
                    # the per-kernel table in $OUT/timeline_path.md, the traces in $OUT/timelines.tgz
      for m in fp32 bf16; do
        STREHL_CACHE="$PWD/.devstate/cache" .devbuild/strehl bench critical-path --set control.unet_math=$m --runs 300 \
          --warmup 50 --timeline "$OUT/tl/path_$m" 2>&1 | grep "timeline\|graph" | tee -a "$OUT/critical_path.log"
        { echo "## bench critical-path, U-Net $m: 30 frames"; python3 profiling/timeline_breakdown.py "$OUT/tl/path_$m" --frames 30; } \
          >> "$OUT/timeline_path.md" 2>&1
      done
      head -60 "$OUT/timeline_path.md"
      (cd "$OUT" && tar czf timelines.tgz tl && rm -rf tl) ;;
    policy-survey)  # the acting policy's formulations beside the default (about 2 min): the critical path in fp32 and bf16
                    # with the implicit kernel (lanes, then 3xTF32 tensor cores), the tuned cuBLASLt products, the direct
                    # kernel and dependent launches, each alone, twice, interleaved
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2; do
        for switches in "" "STREHL_IMPLICIT_CONV=1" "STREHL_IMPLICIT_CONV=1 STREHL_IMPLICIT_MMA=1" "STREHL_TUNED_GEMM=1" \
                        "STREHL_DIRECT_CONV=1" "STREHL_PDL=1"; do
          for m in fp32 bf16; do time_critical_path "$switches" --set control.unet_math=$m; done
        done
      done ;;
    streamed-check)  # the streamed product (nn/streamed_gemm.h) after a change (about 2.5 min): its GPU cases and the loop's
                     # with STREHL_STREAMED_ONE_KERNEL=0 and 1, the implicit cases (lanes, tensor cores), then the
                     # critical path streamed both ways and gemm (the baseline), fp32 and bf16, twice, interleaved
      tests_both_ways STREHL_STREAMED_ONE_KERNEL 'nnStreamed*:UNetLoopParity.*:nnTrainUNet.LoopInference*' streamed_tests
      # the implicit kernels' split sums share the arrival step (kernels/arrival_counts.h): their cases, lanes and tensor cores
      for mma in 0 1; do
        STREHL_IMPLICIT_MMA=$mma STREHL_IMPLICIT_CONV=1 .devbuild/strehl_tests --gtest_brief=1 \
          --gtest_filter='nnImplicit*:UNetLoopParity.Implicit*' 2>&1 | tee "$OUT/implicit_tests_$mma.log" | tail -2
      done
      export STREHL_CACHE="$PWD/.devstate/cache"
      time_streamed_both_ways STREHL_STREAMED_ONE_KERNEL ;;
    gather-check)  # the streamed product gathering its operand (nn/gathered_operand.h; about 3 min): the streamed, fused and
                   # loop cases with both gathers off and on, then the critical path streamed with neither, the im2col
                   # gather, the concat gather and both, beside gemm (the baseline), fp32 and bf16, twice, interleaved
      for gather in 0 1; do
        STREHL_STREAMED_GATHER_IM2COL=$gather STREHL_STREAMED_GATHER_CONCAT=$gather .devbuild/strehl_tests --gtest_brief=1 \
          --gtest_filter='nnStreamed*:UNetLoopParity.*:nnTrainUNet.LoopInference*:nnUNetFused*' 2>&1 \
          | tee "$OUT/gather_tests_$gather.log" | tail -2
      done
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in 1 2; do
        for m in fp32 bf16; do
          for gathers in "0 0" "1 0" "0 1" "1 1"; do
            read -r im2col concat <<< "$gathers"
            time_critical_path "STREHL_STREAMED_GATHER_IM2COL=$im2col STREHL_STREAMED_GATHER_CONCAT=$concat" \
              --set control.unet_conv=streamed --set control.unet_math=$m
          done
          time_critical_path "" --set control.unet_conv=gemm --set control.unet_math=$m
        done
      done ;;
    path-check)  # the critical path since the thirty-fifth session (about 1.5 min): gemm bf16 and fp32, streamed fp32, the
                 # policy through the implicit kernel (STREHL_IMPLICIT_CONV=1) beside the gemm U-Net, and a bf16 timeline
      export STREHL_CACHE="$PWD/.devstate/cache"
      for switches in "" "STREHL_IMPLICIT_CONV=1"; do
        time_critical_path "$switches" --set control.unet_conv=gemm --set control.unet_math=bf16
        time_critical_path "$switches" --set control.unet_conv=gemm --set control.unet_math=fp32
      done
      time_critical_path "" --set control.unet_conv=streamed  # fp32's default (control.unet_conv: auto)
      time_critical_path "" --set control.unet_conv=streamed --set control.unet_math=bf16  # the deep levels' products streamed
      time_critical_path "" --set control.unet_math=bf16 --set sac.math=tf32  # the policy's GEMMs on TF32 tensor cores
      [ -f /usr/local/cuda/lib64/libcupti.so.13 ] && export STREHL_CUPTI=/usr/local/cuda/lib64/libcupti.so.13
      .devbuild/strehl bench critical-path --set control.unet_math=bf16 --runs 200 --warmup 50 --timeline "$OUT/tl/path_bf16" \
        2>&1 | grep "timeline\|graph" | tee -a "$OUT/critical_path.log"
      python3 profiling/timeline_breakdown.py "$OUT/tl/path_bf16" --frames 30 > "$OUT/timeline_path_bf16.md" 2>&1
      (cd "$OUT" && tar czf timelines.tgz tl && rm -rf tl) ;;
    mma-check)  # the implicit convolution on tensor cores (STREHL_IMPLICIT_MMA, nn/implicit_convolution.h; about 3 min):
                # its GPU cases (and the U-Net, closed-loop, policy and SAC ones with the switch on), then the critical path
                # of the gemm bf16 U-Net (the default), the implicit bf16 U-Net on lanes and on tensor cores, twice,
                # interleaved, with the plans for two blocks an SM too (STREHL_MMA_ONE_BLOCK=0, its GPU cases first),
                # and on tensor cores with the implicit policy (STREHL_IMPLICIT_CONV=1: its 3x3 layers in 3xTF32);
                # STREHL_BIN names another build folder (.devbuild)
      b=${STREHL_BIN:-.devbuild}
      $b/strehl_tests --gtest_brief=1 --gtest_filter='nnImplicit*' 2>&1 | tee "$OUT/gpu_tests_mma.log" | tail -5
      STREHL_IMPLICIT_MMA=1 $b/strehl_tests --gtest_brief=1 --gtest_filter='nnImplicitGpu.UNet*:UNetLoopParity.Implicit*' \
        2>&1 | tee -a "$OUT/gpu_tests_mma.log" | tail -4
      STREHL_IMPLICIT_MMA=1 STREHL_IMPLICIT_CONV=1 $b/strehl_tests --gtest_brief=1 \
        --gtest_filter='nnImplicitGpu.Policy*:SacTrainingGpu.*:*SacParity*' 2>&1 | tee -a "$OUT/gpu_tests_mma.log" | tail -4
      echo "STREHL_MMA_ONE_BLOCK=0" >> "$OUT/gpu_tests_mma.log"
      STREHL_IMPLICIT_MMA=1 STREHL_MMA_ONE_BLOCK=0 $b/strehl_tests --gtest_brief=1 \
        --gtest_filter='nnImplicitGpu.*:UNetLoopParity.Implicit*' 2>&1 | tee -a "$OUT/gpu_tests_mma.log" | tail -4
      export STREHL_CACHE="$PWD/.devstate/cache"
      for r in 1 2; do
        time_critical_path "" --set control.unet_math=bf16
        for t in 0 1; do time_critical_path "STREHL_IMPLICIT_MMA=$t" --set control.unet_conv=implicit --set control.unet_math=bf16; done
        time_critical_path "STREHL_IMPLICIT_MMA=1 STREHL_MMA_ONE_BLOCK=0" --set control.unet_conv=implicit --set control.unet_math=bf16
      done
      time_critical_path "STREHL_IMPLICIT_MMA=1 STREHL_IMPLICIT_CONV=1" --set control.unet_conv=implicit --set control.unet_math=bf16
      STREHL_IMPLICIT_MMA=1 $b/strehl bench critical-path --set control.unet_conv=implicit --set control.unet_math=bf16 \
        --runs 200 --warmup 50 > "$OUT/mma_path.log" 2>&1 ;;
    tuned-check)  # measured cuBLASLt algorithms (STREHL_TUNED_GEMM, engine/core/tuned_gemm.h; about 3 min): its GPU case,
                  # every GPU case with the switch on, then the critical path (bf16, fp32, streamed fp32), the SAC update
                  # (bf16, fp32) and the U-Net training step (fp32, TF32) with it off and on, side by side
      .devbuild/strehl_tests --gtest_filter='TunedGemm*' 2>&1 | tee "$OUT/gpu_tests_tuned_gemm.log" | tail -4
      STREHL_TUNED_GEMM=1 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:*Gpu*' 2>&1 \
        | tee "$OUT/gpu_tests_tuned.log" | tail -4
      export STREHL_CACHE="$PWD/.devstate/cache"
      for r in 1 2; do for m in bf16 fp32; do for t in 0 1; do
        time_critical_path "STREHL_TUNED_GEMM=$t" --set control.unet_math=$m
      done; done; done
      for t in 0 1; do time_critical_path "STREHL_TUNED_GEMM=$t" --set control.unet_conv=streamed; done
      for m in bf16 fp32; do  # what each product kept, in full
        STREHL_TUNED_GEMM=1 .devbuild/strehl bench critical-path --set control.unet_math=$m --runs 200 --warmup 50 \
          > "$OUT/tuned_path_$m.log" 2>&1
      done
      for m in bf16 fp32; do for t in 0 1; do
        STREHL_TUNED_GEMM=$t .devbuild/strehl bench sac --set sac.math=$m --runs 200 --warmup 20 --frames 20 2>&1 \
          | grep -E "update|training frame|tuned gemm" | sed "s/^/[sac.math=$m STREHL_TUNED_GEMM=$t] /" | tee -a "$OUT/sac_tuned.log"
      done; done
      for m in fp32 tf32; do for t in 0 1; do
        STREHL_TUNED_GEMM=$t .devbuild/strehl bench nn --set unet.math=$m --train-steps 100 --runs 10 --warmup 2 2>&1 \
          | grep -E "training step" | sed "s/^/[unet.math=$m STREHL_TUNED_GEMM=$t] /" | tee -a "$OUT/unet_tuned.log"
      done; done ;;
    fork-check)  # the thirty-fifth session's changes (about 2 min): the chunked segmented maximum, im2col / col2im with
                 # fewer divisions, the linear reconstruction on the U-Net's stream (STREHL_FORKED_RECON=0); every GPU
                 # case, the loop's with the switch off too, then the critical path
                 # with the fork and without (bf16 and fp32, twice, interleaved; the policy in bf16 too), and a
                 # timeline without the fork
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='*Parity*:*Gpu*' 2>&1 | tee "$OUT/gpu_tests.log" | tail -6
      STREHL_FORKED_RECON=0 .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='ClosedLoopParity.*:SacTrainingGpu.*:UNetLoopParity.*' \
        2>&1 | tee "$OUT/gpu_tests_unforked.log" | tail -3
      export STREHL_CACHE="$PWD/.devstate/cache"
      for r in 1 2; do for m in bf16 fp32; do for f in 1 0; do
        time_critical_path "STREHL_FORKED_RECON=$f" --set control.unet_math=$m
      done; done; done
      for f in 1 0; do  # the whole bf16 mode: the policy acting in bf16 too (sac.math)
        time_critical_path "STREHL_FORKED_RECON=$f" --set control.unet_math=bf16 --set sac.math=bf16
      done
      [ -f /usr/local/cuda/lib64/libcupti.so.13 ] && export STREHL_CUPTI=/usr/local/cuda/lib64/libcupti.so.13
      STREHL_FORKED_RECON=0 .devbuild/strehl bench critical-path --set control.unet_math=bf16 --runs 200 --warmup 50 \
        --timeline "$OUT/tl/path_bf16_unforked" \
        2>&1 | grep "timeline\|graph" | tee -a "$OUT/critical_path.log"
      (cd "$OUT" && tar czf timelines.tgz tl && rm -rf tl) ;;
    critical-path)  # experiment 8: camera image -> command (U-Net, linear, policy, integrator): fp32 and bf16 on
                    # the GEMM formulation (the default), then cuDNN's formulations in fp32 and TF32
      for f in gemm streamed; do for m in fp32 bf16; do
        STREHL_CACHE="$PWD/.devstate/cache" .devbuild/strehl bench critical-path --set control.unet_conv=$f \
          --set control.unet_math=$m --out "$OUT/critical_path_${f}_$m" 2>&1 | grep -v "^strehl: calibration" \
          | tee -a "$OUT/critical_path.log"
      done; done
      for m in fp32 tf32; do
        STREHL_CACHE="$PWD/.devstate/cache" .devbuild/strehl bench critical-path --set control.unet_conv=heuristic \
          --set control.unet_math=$m --set sac.math=$m --runs 3000 --warmup 300 --out "$OUT/critical_path_cudnn_$m" 2>&1 \
          | grep -v "^strehl: calibration" | tee -a "$OUT/critical_path.log"
      done ;;
    reproduce-quick)  # strehl reproduce --quick, resumable: call again on the warm machine to go on where it stopped
      STREHL_CACHE="$PWD/.devstate/cache" timeout ${REPRODUCE_SECONDS:-560} .devbuild/strehl reproduce --quick \
        --out .devstate/reproduce 2>&1 | grep -v ETA | tail -30
      tar czf "$OUT/reproduce.tgz" --exclude="*.safetensors" --exclude="*.npy" --exclude="*.fits" --exclude="shard*" \
        -C .devstate reproduce ;;
    unet-math)  # issue 4: closed-loop cost of bf16 and TF32 U-Net inference, same seeds, on a U-Net already in .devstate
      U=$(ls -d .devstate/reproduce/unet-m9 .devstate/unet-m9 2>/dev/null | head -1)
      [ -n "$U" ] || { echo "unet-math: no trained U-Net in .devstate (run reproduce-quick or rl-m9 first)"; continue; }
      for m in fp32 bf16 tf32; do
        f=gemm; [ $m = tf32 ] && f=heuristic  # TF32 is cuDNN's
        STREHL_CACHE="$PWD/.devstate/cache" .devbuild/strehl run configs/paper/m9_r12.yaml --set control.controller=unet+linear \
          --set control.unet="$U" --set control.gain_nl=0.5 --set control.gain_hddm=0.4 --set control.gain_tt=0.4 \
          --set control.unet_math=$m --set control.unet_conv=$f --envs 5 --frames 2000 --out "$OUT/unet_math_$m" 2>&1 | tail -3 | tee -a "$OUT/unet_math.log"
      done ;;
    fused-check)  # the fused U-Net eval forward and the split-K streamed kernel: their GPU cases, then the critical
                  # path fused vs layer by layer (gemm fp32), and fused in bf16 and streamed, same call
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='nnUNetFused*:nnStreamedGpu*:nnParity.Bf16*' 2>&1 \
        | tee "$OUT/fused_tests.log" | tail -8
      for spec in "gemm fp32 false" "gemm fp32 true" "gemm bf16 false" "gemm bf16 true" "streamed fp32 true" "streamed bf16 true"; do
        set -- $spec
        STREHL_CACHE="$PWD/.devstate/cache" .devbuild/strehl bench critical-path --set control.unet_conv=$1 \
          --set control.unet_math=$2 --set control.unet_fused=$3 --runs 2000 --warmup 200 --out "$OUT/critical_path_$1_$2_fused_$3" \
          2>&1 | grep -E "^bench|graph" | sed "s/^/[$spec] /" | tee -a "$OUT/critical_path.log"
      done ;;
    thin)  # our strict-fp32 kernels for the SAC first stages (STREHL_THIN_CONV, nn/thin_convolution.h; about 2 min):
           # their GPU case, the parity cases of the SAC update and the layers with the switch on and off, then the
           # strict-fp32 update off / on, twice. (The thirty-third session's call also timed the kernels' weight
           # gradient for the 64 -> 64 layers: 0.16 ms slower than cuDNN's, sac_speed.md section 18.)
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='nnThinConvGpu.*' 2>&1 | tee "$OUT/gpu_tests_thin.log" | tail -4
      for s in 1 0; do
        STREHL_THIN_CONV=$s .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='SacParity.*:SacTrainingGpu.*:nnParity.*' \
          2>&1 | tee -a "$OUT/gpu_tests_thin.log" | tail -4
      done
      for s in 0 1 0 1; do
        STREHL_CACHE="$PWD/.devstate/cache" STREHL_THIN_CONV=$s .devbuild/strehl bench sac --set sac.math=fp32 --runs 100 \
          --warmup 10 --frames 10 2>&1 | grep -E "SAC update|training frame" | sed "s/^/[fp32, STREHL_THIN_CONV=$s] /" \
          | tee -a "$OUT/bench_thin.log"
      done ;;
    seeds)  # issue 5's seeds in parallel (about 6 min): its GPU case, the bf16 training frame with 1, 2 and 3 agents
            # (one stream each), with sac.overlap_updates (a frame's updates beside the next frame's env step), 3 on
            # one stream; then ncu of one bf16 update with each class's SM and DRAM throughput, the room another
            # agent's kernels would have beside it (ncu_breakdown.py)
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='SacTraining*AgentStreams*' 2>&1 | tee "$OUT/gpu_tests_seeds.log" | tail -3
      export STREHL_CACHE="$PWD/.devstate/cache"
      for run in "1 false" "1 true" "2 false" "3 false" "3 true"; do
        set -- $run
        .devbuild/strehl bench sac --set sac.math=bf16 --set sac.overlap_updates=$2 --agents $1 --runs 20 --warmup 5 \
          --frames 50 2>&1 | grep -E "SAC update|training frame" | sed "s/^/[bf16, $1 agent(s), overlap_updates $2] /" \
          | tee -a "$OUT/seeds.log"
      done
      .devbuild/strehl bench sac --set sac.math=bf16 --set sac.agent_streams=false --agents 3 --runs 20 --warmup 5 \
        --frames 50 2>&1 | grep "training frame" | sed "s/^/[bf16, 3 agents, one stream] /" | tee -a "$OUT/seeds.log"
      [ "${SEEDS_NCU:-1}" = 1 ] || continue  # SEEDS_NCU=0: the timings only (about 3 min)
      NCU_LAUNCHES=${NCU_LAUNCHES:-600} bash profiling/ncu.sh sac "sac update" "$OUT/ncu_sac_bf16" -- --set sac.math=bf16 \
        --set sac.conv_algorithms=heuristic 2>&1 | tail -1
      python3 profiling/ncu_breakdown.py "$OUT/ncu_sac_bf16/sac.csv" --end soft_update 2>&1 | tee "$OUT/ncu_sac_bf16.md"
      find "$OUT" -name "*.ncu-rep" -delete
      (cd "$OUT" && tar czf seeds_ncu.tgz ncu_sac_bf16 && rm -rf ncu_sac_bf16) ;;
    agent-streams)  # sac.agent_streams: its GPU case, then the 3-agent training frame on one stream and on one per agent
      .devbuild/strehl_tests --gtest_brief=1 --gtest_filter='SacTraining*AgentStreams*' 2>&1 | tail -4
      for f in false true; do
        STREHL_CACHE="$PWD/.devstate/cache" .devbuild/strehl bench sac --set sac.math=tf32 --set sac.agent_streams=$f \
          --agents 3 --runs 50 --warmup 5 --frames 30 2>&1 | tail -1 | sed "s/^/[agent_streams $f] /" | tee -a "$OUT/agent_streams.log"
      done ;;
    stages)  # bench sim's per-stage device times at B = 1 and 64
      .devbuild/strehl bench sim --envs 1,64 --stages --frames 50 2>&1 | tee "$OUT/bench_stages.log" ;;
    run)  # strehl run, 2000 frames of 4 environments
      .devbuild/strehl run --frames 2000 --envs 4 --out "$OUT/run" 2>&1 | tail -8 ;;
  esac
done
