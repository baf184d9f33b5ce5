// Shared test helpers: the contexts under test and the tolerances, kept in one place.
#pragma once
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <vector>

#include "engine/core/context.h"

namespace strehl::testing {

// Parity tolerances (relative L2 error, ||gpu - cpu|| / ||cpu||).
constexpr double kParityFp32 = 1e-5;     // element-wise fp32 arithmetic, different libm
constexpr double kParityFft = 1e-5;      // cuFFT vs FFTW on 2048^2 arrays
constexpr double kParityReduction = 1e-5;

inline std::unique_ptr<Context> cpu_context() { return std::make_unique<Context>(Device::cpu); }

// The GPU context, or nullptr after marking the test skipped (no GPU / CPU-only build).
inline std::unique_ptr<Context> gpu_context_or_skip() {
  if (!cuda_device_present()) return nullptr;
  return std::make_unique<Context>(Device::cuda);
}
#define STREHL_GPU_OR_SKIP(var)                                          \
  auto var = ::strehl::testing::gpu_context_or_skip();                   \
  if (!var) GTEST_SKIP() << "no CUDA GPU on this machine: parity case skipped"

inline double relative_l2(const std::vector<float>& a, const std::vector<float>& ref) {
  double num = 0, den = 0;
  for (size_t i = 0; i < ref.size(); ++i) {
    double d = double(a[i]) - double(ref[i]);
    num += d * d;
    den += double(ref[i]) * double(ref[i]);
  }
  return den > 0 ? std::sqrt(num / den) : std::sqrt(num);
}

}  // namespace strehl::testing
