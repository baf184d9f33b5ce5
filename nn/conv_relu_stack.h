// A chain of 3x3 convolutions (stride 1, padding 1, bias), each followed by ReLU: the trunks of the
// SAC policy and critics (SPEC.md section 5), which keep the grid's size. Keys "<prefix>.<i>"
// as the authors' nn.ModuleList (pi_list.0, q1_list.1, ...). Each stage is one Conv2d with its bias
// and ReLU fused (conv2d.h); backward: dx = dy [y > 0], then the convolution's rule; parameter
// gradients accumulate into the slab.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "nn/conv2d.h"

namespace strehl::nn {

struct ConvReluStackConfig {
  int in_channels = 1, width = 1, count = 1;  // `count` stages: in_channels -> width, then width -> width
  // As Conv2dConfig's. channels_last: the stages run NHWC; the stack takes an NCHW input (copied to
  // NHWC) and returns an NHWC output, and its input gradient comes back NCHW.
  bool tf32 = false, measured = false, channels_last = false, small_batch_gemm = false;
};

class ConvReluStack {
 public:
  // Xavier-uniform weights, zero biases.
  ConvReluStack(ParameterSlab& slab, const std::string& prefix, const ConvReluStackConfig& config);

  // The last stage's ReLU output, valid until the next forward.
  ConstTensor forward(const Context& ctx, ConstTensor x);
  // dy: the gradient of the last forward's output. Returns dx unless skipped.
  ConstTensor backward(const Context& ctx, ConstTensor dy, InputGrad input_grad,
                       ParamGrad param_grad = ParamGrad::accumulate);
  // backward() to the gradient of ONE input channel only (n x 1 x h x w), e.g. the critics' action
  // channel (Conv2d::input_channel_backward).
  ConstTensor input_channel_backward(const Context& ctx, ConstTensor dy, int channel,
                                     ParamGrad param_grad = ParamGrad::accumulate);
  int width() const { return width_; }
  std::vector<const Conv2d*> convolutions() const;

 private:
  struct Stage {
    std::unique_ptr<Conv2d> conv;
    ConstTensor input, output;  // of the last forward (output: after the ReLU)
  };
  // Down to the first stage's output gradient (the stages above it, in reverse).
  ConstTensor backward_to_first_stage(const Context& ctx, ConstTensor dy, ParamGrad param_grad);
  int width_;
  bool channels_last_;
  std::vector<Stage> stages_;
  TensorStorage input_nhwc_, input_grad_nchw_;
};

}  // namespace strehl::nn
