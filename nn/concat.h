// Channel concatenation of two NCHW tensors (torch.cat(dim=1)), the U-Net's skip connection.
// Backward splits the gradient: da = dy[:, :ca], db = dy[:, ca:].
#pragma once
#include <utility>

#include "kernels/bfloat16.h"
#include "nn/gathered_operand.h"
#include "nn/tensor.h"

namespace strehl::nn {

class ChannelConcat {
 public:
  ConstTensor forward(const Context& ctx, ConstTensor a, ConstTensor b);
  // Returns {da, db} for the dims of the last forward; views stay valid until the next backward.
  std::pair<ConstTensor, ConstTensor> backward(const Context& ctx, ConstTensor dy);

 private:
  Dims a_, b_;
  TensorStorage output_, grad_a_, grad_b_;
};

// A transposed convolution's input in the U-Net's fused inference forward (gathered_operand.h's
// ConcatOperand: the channels of a, then those of b, each through its transform), written CNHW (the
// GEMM's operand; NCHW at batch 1) as floats or rounded to bfloat16.
void concat_transformed_cnhw(const Context& ctx, const ConcatOperand& x, float* out);
void concat_transformed_cnhw(const Context& ctx, const ConcatOperand& x, bfloat16_bits* out);

}  // namespace strehl::nn
