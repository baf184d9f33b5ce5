// A chain of 3x3 convolutions (stride 1, padding 1, bias), each followed by ReLU: the trunks of the
// SAC policy and critics (SPEC.md section 5), which keep the grid's size. Keys "<prefix>.<i>"
// as the authors' nn.ModuleList (pi_list.0, q1_list.1, ...). Backward: ReLU dx = dy [x > 0], then
// the convolution's rule (conv2d.h); parameter gradients accumulate into the slab.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "nn/conv2d.h"
#include "nn/elementwise.h"

namespace strehl::nn {

class ConvReluStack {
 public:
  // `count` stages: in_channels -> width, then width -> width. Xavier-uniform weights, zero biases.
  ConvReluStack(ParameterSlab& slab, const std::string& prefix, int in_channels, int width, int count, bool tf32);

  // The last stage's ReLU output, valid until the next forward.
  ConstTensor forward(const Context& ctx, ConstTensor x);
  // dy: the gradient of the last forward's output. Returns dx unless skipped.
  ConstTensor backward(const Context& ctx, ConstTensor dy, InputGrad input_grad,
                       ParamGrad param_grad = ParamGrad::accumulate);
  int width() const { return width_; }

 private:
  struct Stage {
    std::unique_ptr<Conv2d> conv;
    std::unique_ptr<ElementwiseActivation> relu;
    ConstTensor input, conv_out;  // of the last forward
  };
  int width_;
  std::vector<Stage> stages_;
};

}  // namespace strehl::nn
