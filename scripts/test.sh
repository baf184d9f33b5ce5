#!/usr/bin/env bash
# Build (Release; CUDA backend when nvcc is found) and run the whole test suite. GPU parity cases
# skip with a message on machines without a GPU.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${BUILD:-build}
cmake -S . -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=Release -DSTREHL_CUDA=AUTO
cmake --build "$BUILD" -j"$(nproc)"
# ctest runs tests side by side: OpenMP threads that spin while waiting would steal each other's cores.
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}
ctest --test-dir "$BUILD" --output-on-failure -j"$(nproc)"
