#include "kernels/bfloat16.h"

#include "kernels/float4_access.h"
#include "kernels/launch.h"

namespace strehl {

namespace {
struct alignas(8) Bf16x4 {
  bfloat16_bits v[4];
};
}  // namespace

void convert_to_bfloat16(const Context& ctx, int64_t n, const float* in, bfloat16_bits* out) {
  // Four values a thread (a 16-byte load, an 8-byte store) where aligned: the SAC trunks convert
  // 105 MB gradients at batch 256, and one float a thread leaves HBM half idle.
  if (quad_aligned(n, in) && reinterpret_cast<uintptr_t>(out) % 8 == 0) {
    for_each(ctx, n / 4, [=] STREHL_HD(int64_t q) {
      const Float4 v = load4(in + q * 4);
      Bf16x4 b;
      for (int k = 0; k < 4; ++k) b.v[k] = to_bfloat16(v.v[k]);
      reinterpret_cast<Bf16x4*>(out)[q] = b;
    });
    return;
  }
  for_each(ctx, n, [=] STREHL_HD(int64_t i) { out[i] = to_bfloat16(in[i]); });
}

void copy_to_bfloat16(const Context& ctx, int64_t n, const float* in, Buffer<bfloat16_bits>& copy) {
  if (copy.empty()) copy = Buffer<bfloat16_bits>(ctx, {n});
  convert_to_bfloat16(ctx, n, in, copy.data());
}

}  // namespace strehl
