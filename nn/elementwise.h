// Element-wise activations, each with its derivative: ReLU (dx = dy [x > 0]), LeakyReLU(slope)
// (dx = dy [x > 0] + slope dy [x <= 0]) and tanh (dx = dy (1 - y^2), from the saved output).
// One for_each per pass on either backend.
#pragma once
#include "nn/tensor.h"

namespace strehl::nn {

enum class ActivationKind { relu, leaky_relu, tanh };

class ElementwiseActivation {
 public:
  explicit ElementwiseActivation(ActivationKind kind, float slope = 0.f) : kind_(kind), slope_(slope) {}
  static ElementwiseActivation relu() { return ElementwiseActivation(ActivationKind::relu); }
  static ElementwiseActivation leaky_relu(float slope) { return ElementwiseActivation(ActivationKind::leaky_relu, slope); }
  static ElementwiseActivation tanh() { return ElementwiseActivation(ActivationKind::tanh); }

  ConstTensor forward(const Context& ctx, ConstTensor x);
  // x: the input of the last forward (tanh reads the saved output instead).
  ConstTensor backward(const Context& ctx, ConstTensor x, ConstTensor dy);
  ActivationKind kind() const { return kind_; }

 private:
  ActivationKind kind_;
  float slope_;
  TensorStorage output_, input_grad_;
};

}  // namespace strehl::nn

namespace strehl::nn {

// dx = dy [y > 0] from a ReLU's output y (the same mask as from its input), for fused epilogues.
void relu_gradient_from_output(const Context& ctx, ConstTensor y, ConstTensor dy, Tensor dx);
// out = a + b (two gradients meeting at one tensor); out may alias a or b.
void add_tensors(const Context& ctx, ConstTensor a, ConstTensor b, Tensor out);

}  // namespace strehl::nn
