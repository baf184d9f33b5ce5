// What the benchmarks share: the paper's timing protocol (timed runs, CUDA events, summarised as
// median, mean, standard deviation and 99th percentile) and reproducible random inputs.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "engine/core/tuned_gemm.h"

namespace strehl::cli {

struct Summary {
  double median = 0, mean = 0, std = 0, p99 = 0;
};

inline Summary summarise(std::vector<double> t) {
  Summary s;
  if (t.empty()) return s;
  std::sort(t.begin(), t.end());
  s.median = t[t.size() / 2];
  s.p99 = t[std::min(t.size() - 1, size_t(std::ceil(0.99 * t.size())) - 1)];
  for (double v : t) s.mean += v / t.size();
  for (double v : t) s.std += (v - s.mean) * (v - s.mean) / t.size();
  s.std = std::sqrt(s.std);
  return s;
}

// n values uniform in [lo, hi), the same for a seed on every machine.
inline std::vector<float> uniform(size_t n, unsigned seed, float lo = 0.f, float hi = 1.f) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(lo, hi);
  std::vector<float> v(n);
  for (float& x : v) x = u(rng);
  return v;
}

// With STREHL_TUNED_GEMM=1: every product shape the run tuned, cuBLAS's time and the kept one's.
inline void print_tuned_gemms() {
  const std::vector<std::string> lines = tuned_gemm_log();
  if (lines.empty()) return;
  std::printf("  %zu product shapes tuned (STREHL_TUNED_GEMM, engine/core/tuned_gemm.h):\n", lines.size());
  for (const std::string& line : lines) std::printf("    %s\n", line.c_str());
}

}  // namespace strehl::cli
