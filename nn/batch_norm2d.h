// Batch normalisation over (n, h, w) per channel (PyTorch nn.BatchNorm2d, eps 1e-5, momentum 0.1).
// Train: y = gamma (x - mean_B) / sqrt(var_B + eps) + beta with biased batch variance; the running mean
// and the unbiased running variance move by the momentum. Eval: the running statistics instead.
// Gradients (train), M = n h w, xhat = (x - mean) * inv_std:
//   dgamma += sum dy xhat;  dbeta += sum dy;  dx = gamma inv_std / M (M dy - sum dy - xhat sum dy xhat).
// Eval: dx = gamma dy / sqrt(running_var + eps). GPU train: cuDNN; everything else is shared code.
#pragma once
#include <string>

#include "nn/channel_transform.h"
#include "nn/layer.h"
#include "nn/parameter_slab.h"
#include "nn/tensor.h"

namespace strehl::nn {

class BatchNorm2d {
 public:
  // Registers "<name>.weight", "<name>.bias" (trained) and "<name>.running_mean", "<name>.running_var".
  BatchNorm2d(ParameterSlab& slab, const std::string& name, int channels,
              Initialiser weight_init = Initialiser::constant(1.f));

  void set_training(bool training) { training_ = training; }
  bool training() const { return training_; }
  ConstTensor forward(const Context& ctx, ConstTensor x);
  ConstTensor backward(const Context& ctx, ConstTensor x, ConstTensor dy, InputGrad input_grad = InputGrad::compute);

  // The eval forward as a transform for a kernel that touches the values anyway (the same arithmetic).
  ChannelTransform eval_transform() const;

  static constexpr double kEpsilon = 1e-5;
  static constexpr double kMomentum = 0.1;

 private:
  void check(Dims x) const;
  ParameterSlab& slab_;
  int channels_;
  int weight_, bias_, running_mean_, running_var_;
  bool training_ = true;
  TensorStorage output_, input_grad_, scratch_;
  Buffer<float> saved_mean_, saved_inv_std_;  // of the last training forward
};

}  // namespace strehl::nn
