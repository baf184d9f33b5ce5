// Per-channel bias of an NCHW layer: the broadcast add and its gradient, the sum over (n, h, w).
#pragma once
#include "nn/tensor.h"

namespace strehl::nn {

// y[n, c, h, w] += bias[c]
void add_channel_bias(const Context& ctx, Tensor y, const float* bias);
// db[c] += sum over (n, h, w) of dy[n, c, h, w] (cuDNN's bias reduction on the GPU, double on the CPU).
void accumulate_channel_sums(const Context& ctx, ConstTensor dy, float* db);

}  // namespace strehl::nn
