// Counter-based random numbers (Random123 Philox4x32-10): a value is a pure function of
// (seed, stream, index, draw), so CPU and GPU produce the same integers for the same call, in any
// thread order. Floats derived from them agree to the last few ulps (libm vs CUDA math).
// Streams name what the numbers are for, so that no two uses of one seed overlap.
#pragma once
#include <vector>
#include <Random123/philox.h>

#include <cmath>
#include <cstdint>

#include "kernels/launch.h"

namespace strehl {

enum class RandomStream : uint32_t {
  screen_extrusion = 1,
  photon_noise = 2,
  read_noise = 3,
  screen_initial = 4,
  dataset_commands = 5,
  nn_initialiser = 6,
  reconstruction_trials = 7,  // eval-reconstruction's random mirror shapes
  replay_sampling = 8,        // the SAC replay ring's batch indices
  policy_noise = 9,           // the SAC policy's Gaussian samples
  test = 99,
};

struct RandomKey {
  uint32_t seed;
  uint32_t stream;
};

// Four 32-bit words for (key, index, draw).
STREHL_HD inline r123::Philox4x32::ctr_type philox_words(RandomKey key, uint64_t index, uint32_t draw) {
  r123::Philox4x32 rng;
  r123::Philox4x32::ctr_type c = {{static_cast<uint32_t>(index), static_cast<uint32_t>(index >> 32), draw, 0u}};
  r123::Philox4x32::key_type k = {{key.seed, key.stream}};
  return rng(c, k);
}

// Uniform in (0, 1], never 0, so logs are finite. 32 bits of resolution in double.
STREHL_HD inline double uniform_open(uint32_t word) { return (static_cast<double>(word) + 1.0) * (1.0 / 4294967296.0); }

// Standard normal by Box-Muller on two words of one Philox block (double internally).
STREHL_HD inline double standard_normal(RandomKey key, uint64_t index, uint32_t draw = 0) {
  auto w = philox_words(key, index, draw);
  double u1 = uniform_open(w.v[0]);
  double u2 = uniform_open(w.v[1]);
  return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

// Poisson(mean) sample. Small means: Knuth's product of uniforms. Large means: Hoermann's PTRS
// transformed rejection (1993), exact and O(1). Each attempt consumes one Philox block.
STREHL_HD inline double poisson_sample(RandomKey key, uint64_t index, double mean) {
  if (!(mean > 0.0)) return 0.0;
  uint32_t draw = 0;
  if (mean < 12.0) {
    double limit = exp(-mean), product = 1.0;
    int k = -1;
    for (;;) {
      auto w = philox_words(key, index, draw++);
      for (int j = 0; j < 4; ++j) {
        product *= uniform_open(w.v[j]);
        ++k;
        if (product <= limit) return k;
      }
    }
  }
  const double slam = sqrt(mean), loglam = log(mean);
  const double b = 0.931 + 2.53 * slam, a = -0.059 + 0.02483 * b;
  const double inv_alpha = 1.1239 + 1.1328 / (b - 3.4), vr = 0.9277 - 3.6224 / (b - 2);
  for (;;) {
    auto w = philox_words(key, index, draw++);
    double u = uniform_open(w.v[0]) - 0.5, v = uniform_open(w.v[1]);
    double us = 0.5 - fabs(u);
    double k = floor((2 * a / us + b) * u + mean + 0.43);
    if (us >= 0.07 && v <= vr) return k;
    if (k < 0 || (us < 0.013 && v > us)) continue;
    if (log(v) + log(inv_alpha) - log(a / (us * us) + b) <= -mean + k * loglam - lgamma(k + 1)) return k;
  }
}

// The house convention for B environments: env e uses seed + e (DESIGN.md). Runs that vary other
// things across envs (a gain scan) pass their own per-env seeds instead.
inline std::vector<uint32_t> consecutive_seeds(uint32_t seed, int envs) {
  std::vector<uint32_t> seeds(envs > 0 ? envs : 0);
  for (int e = 0; e < envs; ++e) seeds[e] = seed + uint32_t(e);
  return seeds;
}

}  // namespace strehl
