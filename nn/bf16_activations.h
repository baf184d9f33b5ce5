// bfloat16 activations of the SAC trunks in mixed precision (sac.math: bf16): NHWC tensors of
// bfloat16, the layout and type of cuDNN's bf16 tensor-core kernels, with the passes around those
// kernels. The parameters stay fp32 in the slab (the master weights Adam updates); each forward reads
// a bfloat16 KRSC copy, and the bf16 weight gradient is added back into the slab's fp32 one. The
// passes here run the same arithmetic on the CPU and the GPU (round-to-nearest-even, kernels/bfloat16.h).
#pragma once
#include <cstdint>

#include "kernels/bfloat16.h"
#include "nn/tensor.h"

namespace strehl::nn {

struct Bf16Tensor {
  bfloat16_bits* data = nullptr;
  Dims dims;  // logical (n, c, h, w); stored NHWC
};

struct ConstBf16Tensor {
  const bfloat16_bits* data = nullptr;
  Dims dims;
  ConstBf16Tensor() = default;
  ConstBf16Tensor(const bfloat16_bits* d, Dims s) : data(d), dims(s) {}
  ConstBf16Tensor(Bf16Tensor t) : data(t.data), dims(t.dims) {}  // NOLINT: a view narrows to const
};

// Owning storage of one bf16 activation, regrown only when the shape grows (as TensorStorage).
using Bf16TensorStorage = BasicTensorStorage<bfloat16_bits, Bf16Tensor, ConstBf16Tensor>;

// cuDNN runs a bf16 NHWC convolution on tensor cores only when its input channels are a multiple of 8.
// With 10 or 11 (the SAC trunks' first stages) it falls back to a generic kernel: 265-287 us a forward
// at batch 256 on an H200 (ncu), a quarter of the bf16 update. So a bf16 trunk stores its input with
// this multiple of channels (zeros beyond the real ones), on both backends, and Conv2d pads its KRSC
// weight to match.
inline constexpr int kBf16ChannelMultiple = 8;
inline int bf16_stored_channels(int channels) {
  return (channels + kBf16ChannelMultiple - 1) / kBf16ChannelMultiple * kBf16ChannelMultiple;
}

// d: the logical shape. in NCHW float -> out NHWC bfloat16 stored with stored_c >= d.c channels a
// pixel, the channels from d.c on zero (the trunk's input, padded to kBf16ChannelMultiple).
void nchw_to_nhwc_bfloat16(const Context& ctx, Dims d, const float* in, int stored_c, bfloat16_bits* out);
// Its inverse: in NHWC bfloat16 of stored_c >= d.c channels a pixel -> out NCHW float of d's d.c channels.
void nhwc_bfloat16_to_nchw(const Context& ctx, Dims d, int stored_c, const bfloat16_bits* in, float* out);
// The same layout both sides (NHWC): out[i] = float(in[i]) / bf16(in[i]).
void bfloat16_to_float(const Context& ctx, int64_t n, const bfloat16_bits* in, float* out);
// w: KCRS float (the slab's) -> KRSC bfloat16 (what cuDNN's NHWC kernels read) of krsc_c >= c channels,
// the channels from c on zero (a layer padded to kBf16ChannelMultiple).
void kcrs_to_krsc_bfloat16(const Context& ctx, int k, int c, int r, int s, int krsc_c, const float* in,
                           bfloat16_bits* out);
// out (KCRS float) += in (KRSC bfloat16 of krsc_c >= c channels, the first c read) permuted: cuDNN's bf16
// weight gradient into the slab.
void add_krsc_bfloat16_to_kcrs(const Context& ctx, int k, int c, int r, int s, int krsc_c, const bfloat16_bits* in,
                               float* out);
// NHWC, pixel by pixel: out (out_c channels) = in (in_c channels), channels c < in_c copied and the rest
// zero. Pads a tensor to kBf16ChannelMultiple channels, or strips the padding (out_c < in_c) again.
void copy_channels_bfloat16(const Context& ctx, int64_t pixels, int in_c, const bfloat16_bits* in, int out_c,
                            bfloat16_bits* out);
// y = bf16(max(y + bias[c], 0)) in place (the trunk stage's epilogue); bias may be null.
void add_channel_bias_relu_bfloat16(const Context& ctx, Bf16Tensor y, const float* bias);
// The same epilogue with y written in fp32 (the same values, widened): the last stage of a bf16 trunk,
// whose readers are fp32 layers, in one pass instead of two. conv: the stage's convolution (no bias).
void add_channel_bias_relu_bfloat16_to_float(const Context& ctx, ConstBf16Tensor conv, const float* bias, Tensor y);
// ReLU backward through the output y, with the bias gradient in the same pass:
// dz = dy where y > 0, else 0; db[c] += sum over (n, h, w) of dz (db may be null). Deterministic: on
// the GPU fixed blocks of whole pixels, then per channel in order; on the CPU double sums per channel.
// On the GPU the channels must be a multiple of 8, at most 2048 (16-byte loads of whole pixels).
void relu_gradient_bfloat16(const Context& ctx, ConstBf16Tensor y, ConstBf16Tensor dy, Bf16Tensor dz, float* db);
// The same with y and dy in fp32 (that last stage's backward): dz = bf16(dy) where y > 0.
void relu_gradient_float_to_bfloat16(const Context& ctx, ConstTensor y, ConstTensor dy, Bf16Tensor dz, float* db);

}  // namespace strehl::nn
