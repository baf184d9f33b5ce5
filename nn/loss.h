// Training losses with their gradients. Both write the batch loss into a one-float device buffer (read
// it back only when logging: no host synchronisation per step) and d loss / d prediction into `grad`
// (skipped when null).
//   MSE: mean over all elements of (p - y)^2; grad = 2 (p - y) / count.
//   L1-relative (SPEC section 4): per sample b, over the valid pixels of `mask` (h x w, shared by all
//   samples and channels), l_b = sum |p - y| / (mean |y| + 0.002); the loss is the batch mean of l_b;
//   grad = mask sign(p - y) / ((mean_b |y| + 0.002) n).
#pragma once
#include "nn/tensor.h"

namespace strehl::nn {

constexpr float kL1RelativeFloor = 0.002f;

void mse_loss(const Context& ctx, ConstTensor prediction, ConstTensor target, float* loss, float* grad);
void l1_relative_loss(const Context& ctx, ConstTensor prediction, ConstTensor target, const float* mask, float* loss,
                      float* grad);

}  // namespace strehl::nn
