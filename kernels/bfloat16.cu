#include "kernels/bfloat16.h"

#include "kernels/launch.h"

namespace strehl {

void convert_to_bfloat16(const Context& ctx, int64_t n, const float* in, bfloat16_bits* out) {
  for_each(ctx, n, [=] STREHL_HD(int64_t i) { out[i] = to_bfloat16(in[i]); });
}

void copy_to_bfloat16(const Context& ctx, int64_t n, const float* in, Buffer<bfloat16_bits>& copy) {
  if (copy.empty()) copy = Buffer<bfloat16_bits>(ctx, {n});
  convert_to_bfloat16(ctx, n, in, copy.data());
}

}  // namespace strehl
