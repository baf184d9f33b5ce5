// Channel concatenation of two NCHW tensors (torch.cat(dim=1)), the U-Net's skip connection.
// Backward splits the gradient: da = dy[:, :ca], db = dy[:, ca:].
#pragma once
#include <utility>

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

}  // namespace strehl::nn
