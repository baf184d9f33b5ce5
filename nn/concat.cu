#include "nn/concat.h"

#include "kernels/launch.h"

namespace strehl::nn {
namespace {

// One sample's channel block of `part` sits at channel `first` of the whole (per sample: whole_c planes).
void copy_channels(const Context& ctx, Dims part, int whole_c, int first, const float* from, float* to,
                   bool part_to_whole) {
  const int64_t block = int64_t(part.c) * part.plane(), plane = part.plane();
  for_each(ctx, part.count(), [=] STREHL_HD(int64_t i) {
    int64_t n = i / block, rest = i % block;
    int64_t whole = (n * whole_c + first) * plane + rest;
    if (part_to_whole) to[whole] = from[i];
    else to[i] = from[whole];
  });
}

template <class T>
void concat_transformed_into(const Context& ctx, const ConcatOperand& operand, T* out) {
  STREHL_REQUIRE(operand.columns() < (int64_t(1) << 31), "concat: ", operand.columns(), " columns, over 2^31");
  const ConcatOperand x = operand;
  const int64_t cols = x.columns();
  for_each(ctx, x.rows() * cols, [=] STREHL_HD(int64_t i) { store_as(out[i], x(int(i / cols), int(i % cols))); });
}

}  // namespace

void concat_transformed_cnhw(const Context& ctx, const ConcatOperand& x, float* out) {
  concat_transformed_into(ctx, x, out);
}
void concat_transformed_cnhw(const Context& ctx, const ConcatOperand& x, bfloat16_bits* out) {
  concat_transformed_into(ctx, x, out);
}

ConstTensor ChannelConcat::forward(const Context& ctx, ConstTensor a, ConstTensor b) {
  STREHL_REQUIRE(a.dims.n == b.dims.n && a.dims.h == b.dims.h && a.dims.w == b.dims.w,
                 "concat: tensors ", a.dims.str(), " and ", b.dims.str(), " differ outside the channel axis");
  a_ = a.dims;
  b_ = b.dims;
  Tensor y = output_.resize(ctx, {a.dims.n, a.dims.c + b.dims.c, a.dims.h, a.dims.w});
  copy_channels(ctx, a_, y.dims.c, 0, a.data, y.data, true);
  copy_channels(ctx, b_, y.dims.c, a_.c, b.data, y.data, true);
  return y;
}

std::pair<ConstTensor, ConstTensor> ChannelConcat::backward(const Context& ctx, ConstTensor dy) {
  Dims whole{a_.n, a_.c + b_.c, a_.h, a_.w};
  STREHL_REQUIRE(dy.dims == whole, "concat: output gradient ", dy.dims.str(), " does not match the output ",
                 whole.str());
  Tensor da = grad_a_.resize(ctx, a_), db = grad_b_.resize(ctx, b_);
  copy_channels(ctx, a_, whole.c, 0, dy.data, da.data, false);
  copy_channels(ctx, b_, whole.c, a_.c, dy.data, db.data, false);
  return {da, db};
}

}  // namespace strehl::nn
