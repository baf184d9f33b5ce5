// Division by a divisor fixed before a launch, as one multiply-high and a shift (Granlund and Montgomery,
// "Division by invariant integers using multiplication", 1994; the round-up form CUTLASS's FastDivmod
// uses). On the GPU a `/` or `%` of two runtime ints is a sequence of about 20 instructions; index
// arithmetic that divides every staged value by the same stride pays that many times a thread.
// Exact for 0 <= n < 2^31 and 1 <= d < 2^31, so CPU twins that use it compute the same indices.
#pragma once
#include <cstdint>

#include "kernels/launch.h"  // STREHL_HD

namespace strehl {

struct FastDivmod {
  int divisor = 1;  // 1 <= divisor < 2^31 (the shapes' sizes and strides, a chunk's channels)
  uint32_t multiplier = 0;  // 0 for divisor 1 (the quotient is n)
  uint32_t shift = 0;

  FastDivmod() = default;
  STREHL_HD explicit FastDivmod(int d) : divisor(d) {
    if (d == 1) return;
    uint32_t log2_up = 0;  // ceil(log2(d))
    while ((uint64_t(1) << log2_up) < uint64_t(d)) ++log2_up;
    const uint32_t p = 31 + log2_up;
    multiplier = uint32_t(((uint64_t(1) << p) + uint64_t(d) - 1) / uint64_t(d));
    shift = p - 32;
  }
  STREHL_HD int div(int n) const {
    if (multiplier == 0) return n;
#if defined(__CUDA_ARCH__)
    return int(__umulhi(uint32_t(n), multiplier) >> shift);
#else
    return int(uint32_t((uint64_t(uint32_t(n)) * multiplier) >> 32) >> shift);
#endif
  }
  STREHL_HD void divmod(int n, int& quotient, int& remainder) const {
    quotient = div(n);
    remainder = n - quotient * divisor;
  }
};

}  // namespace strehl
