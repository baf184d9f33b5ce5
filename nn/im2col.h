// The CPU convolution's data movement: im2col / col2im over a whole batch and the NCHW <-> CNHW
// permutes that turn a batched convolution into one GEMM (the GPU path uses cuDNN instead).
// Column matrix layout, row-major: row = (c, kh, kw), column = (n, oh, ow).
#pragma once
#include <cstdint>

#include "engine/core/context.h"
#include "kernels/bfloat16.h"
#include "nn/channel_transform.h"

namespace strehl::nn {

// A convolution's geometry on one side: image (c, h, w) -> output (oh, ow) for kernel k, stride, padding.
struct ConvGeometry {
  int n, c, h, w;
  int kh, kw, stride, padding;
  int out_h() const { return (h + 2 * padding - kh) / stride + 1; }
  int out_w() const { return (w + 2 * padding - kw) / stride + 1; }
  int64_t rows() const { return int64_t(c) * kh * kw; }
  int64_t columns() const { return int64_t(n) * out_h() * out_w(); }
};

// `input` is applied to each image value read (padding stays zero).
void im2col(const Context& ctx, const ConvGeometry& g, const float* image, float* columns,
            const ChannelTransform& input = {});
// The same with the columns rounded to bfloat16 (the bf16 GEMM's input).
void im2col(const Context& ctx, const ConvGeometry& g, const float* image, bfloat16_bits* columns,
            const ChannelTransform& input = {});
// image = `output` of the sum of the columns scattered back (written as a gather: no atomics,
// overwrites image).
void col2im(const Context& ctx, const ConvGeometry& g, const float* columns, float* image,
            const ChannelTransform& output = {});
// (n, c, plane) <-> (c, n, plane)
void nchw_to_cnhw(const Context& ctx, int n, int c, int64_t plane, const float* in, float* out);
void cnhw_to_nchw(const Context& ctx, int n, int c, int64_t plane, const float* in, float* out);

}  // namespace strehl::nn
