// bfloat16 held as its 16 bits (the upper half of an IEEE float), converted with round-to-nearest-
// even as cuBLAS and PyTorch do, identically on the host and in kernels. The reduced-precision U-Net
// (control.unet_math: bf16) keeps its weights and GEMM inputs this way; products accumulate in fp32.
#pragma once
#include <cstdint>
#include <cstring>

#include "engine/core/buffer.h"
#include "engine/core/context.h"

#if defined(__CUDACC__)
#define STREHL_BF16_HD __host__ __device__
#else
#define STREHL_BF16_HD
#endif

namespace strehl {

using bfloat16_bits = uint16_t;

STREHL_BF16_HD inline uint32_t float_bits(float f) {
#if defined(__CUDA_ARCH__)
  return __float_as_uint(f);
#else
  uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  return u;
#endif
}

STREHL_BF16_HD inline bfloat16_bits to_bfloat16(float f) {
  const uint32_t u = float_bits(f);
  if ((u & 0x7fffffffu) > 0x7f800000u) return bfloat16_bits((u >> 16) | 0x40u);  // NaN stays a (quiet) NaN
  return bfloat16_bits((u + 0x7fffu + ((u >> 16) & 1u)) >> 16);
}

STREHL_BF16_HD inline float from_bfloat16(bfloat16_bits b) {
  const uint32_t u = uint32_t(b) << 16;
#if defined(__CUDA_ARCH__)
  return __uint_as_float(u);
#else
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
#endif
}

// v into a float or a bfloat16 slot: kernels that write either (im2col, the fused U-Net's concat).
STREHL_BF16_HD inline void store_as(float& out, float v) { out = v; }
STREHL_BF16_HD inline void store_as(bfloat16_bits& out, float v) { out = to_bfloat16(v); }

#if defined(__CUDACC__)
// Four bfloat16 values as one 8-byte load holds them (the first in the low half of x) as floats: the weight-streaming
// kernels' bf16 rows.
__device__ inline float4 widen_bfloat16x4(uint2 q) {
  return {from_bfloat16(bfloat16_bits(q.x & 0xffffu)), from_bfloat16(bfloat16_bits(q.x >> 16)),
          from_bfloat16(bfloat16_bits(q.y & 0xffffu)), from_bfloat16(bfloat16_bits(q.y >> 16))};
}
#endif

// out[i] = to_bfloat16(in[i]) for n values (device or host, as ctx).
void convert_to_bfloat16(const Context& ctx, int64_t n, const float* in, bfloat16_bits* out);
// The same into `copy`, allocated on first use (a layer's bf16 weights).
void copy_to_bfloat16(const Context& ctx, int64_t n, const float* in, Buffer<bfloat16_bits>& copy);

}  // namespace strehl
