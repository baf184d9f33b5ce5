// Per-channel bias of an NCHW layer: the broadcast add (optionally with a fused ReLU) and its
// gradient, the sum over (n, h, w).
#pragma once
#include "nn/tensor.h"

namespace strehl::nn {

// y[n, c, h, w] += bias[c]; channels_last: y stored NHWC.
void add_channel_bias(const Context& ctx, Tensor y, const float* bias, bool channels_last = false);
// y[n, c, h, w] = max(y[n, c, h, w] + bias[c], 0) in one pass; bias may be null (ReLU only).
void add_channel_bias_relu(const Context& ctx, Tensor y, const float* bias, bool channels_last = false);
// db[c] += sum over (n, h, w) of dy[n, c, h, w]. GPU: float partial sums over blocks of whole
// samples, then per channel, in a fixed order (deterministic); CPU: double accumulation.
void accumulate_channel_sums(const Context& ctx, ConstTensor dy, float* db);
// Whether the ReLU layers' bias passes are fused: the forward's into cuDNN's convolution, the
// backward's into the ReLU gradient (below). STREHL_FUSED_RELU=0 turns both off, for benchmarks.
bool fused_relu_passes();
// ReLU backward through the output y and the bias gradient in one pass (the SAC trunks' backward):
// dz = dy where y > 0, else 0; db[c] += sum over (n, h, w) of dz. GPU only (NCHW, and NHWC with
// channels a multiple of 4, at most 1024): returns false, doing nothing, elsewhere, for the two
// separate passes. Deterministic, in the order of accumulate_channel_sums.
bool relu_gradient_with_channel_sums(const Context& ctx, ConstTensor y, ConstTensor dy, Tensor dz, float* db,
                                     bool channels_last);
// out[e] += sum over i of partials[e chunks + i] for e < entries, each in a fixed order (GPU only):
// the second pass of the two-pass sums here and of the SAC heads' weight gradient (tap_convolution.cu).
void accumulate_partial_sums(const Context& ctx, const float* partials, int entries, int chunks, float* out);
// The same for dy stored NHWC: db += dy (c x n h w, column-major) * ones, one GEMM (cuBLAS / Eigen);
// ones: n h w floats equal to 1.
void accumulate_channel_sums_channels_last(const Context& ctx, ConstTensor dy, const float* ones, float* db);

}  // namespace strehl::nn
