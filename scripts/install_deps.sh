#!/usr/bin/env bash
# The Debian/Ubuntu packages strehl builds against (CUDA, cuFFT, cuBLAS come with the CUDA toolkit).
set -euo pipefail
export DEBIAN_FRONTEND=noninteractive
PACKAGES=(cmake ninja-build g++ pkg-config libeigen3-dev libyaml-cpp-dev libfftw3-dev libcfitsio-dev librandom123-dev
          libcli11-dev libgtest-dev python3-matplotlib)
if ! dpkg -s "${PACKAGES[@]}" >/dev/null 2>&1; then
  SUDO=$([ "$(id -u)" = 0 ] || echo sudo)
  $SUDO apt-get update -q
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${PACKAGES[@]}"
fi
