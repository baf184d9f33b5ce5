// Shared test helpers: the contexts under test and the tolerances, kept in one place.
#pragma once
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <memory>
#include <string>
#include <vector>

#include "engine/core/context.h"

namespace strehl::testing {

// Parity tolerances (relative L2 error, ||gpu - cpu|| / ||cpu||).
constexpr double kParityFp32 = 1e-5;     // element-wise fp32 arithmetic, different libm
constexpr double kParityFft = 1e-5;      // cuFFT vs FFTW on 2048^2 arrays
constexpr double kParityReduction = 1e-5;
// A chain of FFTs, masks and normalisations (WFS images and signals, PSFs) on non-trivial phases.
constexpr double kParityPipeline = 1e-4;

// Where the sources (configs/) and the strehl binary are: the build-time paths unless the
// environment says otherwise (a build carried to another machine, see profiling/device_run.sh).
inline const char* path_from_env(const char* variable, const char* fallback) {
  const char* value = std::getenv(variable);
  return value && *value ? value : fallback;
}
#define STREHL_SOURCE_DIR ::strehl::testing::path_from_env("STREHL_SOURCE_DIR", STREHL_SOURCE_DIR_DEFAULT)
#define STREHL_BINARY ::strehl::testing::path_from_env("STREHL_BINARY", STREHL_BINARY_DEFAULT)

// A shell command's exit code and stdout + stderr.
struct CliResult {
  int code;
  std::string output;
};
inline CliResult run_command(const std::string& command_line) {
  const std::string command = command_line + " 2>&1";
  FILE* pipe = popen(command.c_str(), "r");
  std::string output;
  char buffer[4096];
  while (size_t n = fread(buffer, 1, sizeof buffer, pipe)) output.append(buffer, n);
  const int status = pclose(pipe);
  return {WEXITSTATUS(status), output};
}
// One run of the strehl binary; `environment` (e.g. "STREHL_CACHE=/tmp/x") is prepended to the command.
inline CliResult run_strehl(const std::string& args, const std::string& environment = "") {
  return run_command(environment + (environment.empty() ? "" : " ") + STREHL_BINARY + " " + args);
}

// A whole text file ("" when it cannot be read).
inline std::string read_text(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

// Whether a python3 with matplotlib is there to draw the commands' PNGs (apps/plot_script.h).
inline bool have_matplotlib() {
  return std::system("python3 -c 'import matplotlib' 2>/dev/null || /usr/bin/python3 -c 'import matplotlib' 2>/dev/null") == 0;
}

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

// Where a and ref differ most, and how many elements differ by more than `over`: for failure messages.
inline std::string worst_difference(const std::vector<float>& a, const std::vector<float>& ref, double over = 1e-3) {
  size_t worst = 0, count = 0;
  double largest = -1;
  for (size_t i = 0; i < ref.size() && i < a.size(); ++i) {
    const double d = std::fabs(double(a[i]) - double(ref[i]));
    if (d > largest) largest = d, worst = i;
    if (d > over) ++count;
  }
  if (largest < 0) return "; nothing to compare";
  return "; largest difference " + std::to_string(largest) + " at element " + std::to_string(worst) + " (" +
         std::to_string(a[worst]) + " vs " + std::to_string(ref[worst]) + "), " + std::to_string(count) + " of " +
         std::to_string(ref.size()) + " elements differ by more than " + std::to_string(over);
}

}  // namespace strehl::testing
