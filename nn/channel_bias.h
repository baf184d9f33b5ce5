// Per-channel bias of an NCHW layer: the broadcast add (optionally with a fused ReLU) and its
// gradient, the sum over (n, h, w).
#pragma once
#include "nn/tensor.h"

namespace strehl::nn {

// y[n, c, h, w] += bias[c]
void add_channel_bias(const Context& ctx, Tensor y, const float* bias);
// y[n, c, h, w] = max(y[n, c, h, w] + bias[c], 0) in one pass; bias may be null (ReLU only).
void add_channel_bias_relu(const Context& ctx, Tensor y, const float* bias);
// db[c] += sum over (n, h, w) of dy[n, c, h, w]. GPU: one block per channel, float partial sums in
// a fixed order (deterministic); CPU: double accumulation.
void accumulate_channel_sums(const Context& ctx, ConstTensor dy, float* db);

}  // namespace strehl::nn
