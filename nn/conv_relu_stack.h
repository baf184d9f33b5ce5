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
  // Mixed precision (with channels_last): the stages exchange bfloat16 activations (Conv2d::forward_bf16);
  // the stack's input, output and gradients stay fp32, converted at its ends. Small batches that
  // small_batch_gemm serves (a policy acting) run the fp32 stages on the same fp32 weights.
  bool bf16 = false;
};

class ConvReluStack {
 public:
  // Xavier-uniform weights, zero biases.
  ConvReluStack(ParameterSlab& slab, const std::string& prefix, const ConvReluStackConfig& config);

  // The last stage's ReLU output, valid until the next forward.
  ConstTensor forward(const Context& ctx, ConstTensor x);
  // The same output where no backward follows (the policy acting): where every stage's forward is im2col + GEMM
  // (a small batch on the GPU, or the CPU), each stage's bias and ReLU run inside the next stage's im2col instead of
  // a pass of their own (the same arithmetic, so the same bits); else forward(). A backward after it is refused.
  ConstTensor forward_inference(const Context& ctx, ConstTensor x);
  // dy: the gradient of the last forward's output. Returns dx unless skipped.
  ConstTensor backward(const Context& ctx, ConstTensor dy, InputGrad input_grad,
                       ParamGrad param_grad = ParamGrad::accumulate);
  // backward() to the gradient of ONE input channel only (n x 1 x h x w), e.g. the critics' action
  // channel (Conv2d::input_channel_backward).
  ConstTensor input_channel_backward(const Context& ctx, ConstTensor dy, int channel,
                                     ParamGrad param_grad = ParamGrad::accumulate);
  int width() const { return config_.width; }
  std::vector<const Conv2d*> convolutions() const;

 private:
  struct Stage {
    std::unique_ptr<Conv2d> conv;
    ConstTensor input, output;  // of the last forward (output: after the ReLU)
    ConstBf16Tensor input_bf16; // of the last bf16 forward
  };
  // Down to the first stage's output gradient (the stages above it, in reverse).
  ConstTensor backward_to_first_stage(const Context& ctx, ConstTensor dy, ParamGrad param_grad);
  // bf16: down to the first stage's output gradient; empty for a one-stage stack (its stage takes dy in fp32)
  ConstBf16Tensor backward_to_first_stage_bf16(const Context& ctx, ConstTensor dy, ParamGrad param_grad);
  bool runs_bf16(Dims x) const;  // bf16, except the batches small_batch_gemm serves
  void refuse_after_inference_forward() const;
  ConvReluStackConfig config_;
  bool last_bf16_ = false;  // the last forward ran the bf16 stages
  bool last_inference_ = false;  // the last forward was forward_inference(): a backward is refused (folded, it kept no stage outputs)
  std::vector<Stage> stages_;
  TensorStorage input_nhwc_, input_grad_nchw_, output_fp32_;
  Bf16TensorStorage input_bf16_;
};

}  // namespace strehl::nn
