// The SAC twin critic of SPEC.md section 5 (the authors' QNetworkCNNActuators): two independent
// stacks Q1 (q1_list.i) and Q2 (q2_list.i) on concat(state, action), C + 1 channels: `layers` 3x3
// conv + ReLU stages of width `hidden`, then a 3x3 conv to one channel, times the 0/1 actuator mask,
// so each Q is a per-actuator G x G map. Xavier-uniform weights, zero biases. The stacks run one
// after the other on the shared concatenated input. Backward: dQ times the mask into each stack's
// last conv, then down each stack; d/d action (for the actor loss) is the sum of the two stacks'
// action-channel input gradients (ConvReluStack::input_channel_backward: no state-channel gradient).
#pragma once
#include <memory>

#include "nn/concat.h"
#include "nn/conv_relu_stack.h"

namespace strehl::nn {

struct TwinCriticConfig {
  int state_channels = 10;
  int hidden = 64;
  int layers = 2;  // conv + ReLU stages before the output conv (the authors' num_layers_critic)
  int grid_px = 40;
  bool tf32 = false;
  bool measured = false;  // cuDNN algorithms by timing (Conv2dConfig::measured)
  bool channels_last = false;  // trunks and heads on NHWC activations (Conv2dConfig::channels_last)
  bool bf16 = false;  // the trunks' activations in bfloat16 (ConvReluStackConfig::bf16)
  bool tf32_heads = false;  // the heads' tap GEMMs on TF32 tensor cores (Conv2dConfig::tf32_taps)
};

class TwinCritic {
 public:
  // Registers q1_list.{0..layers}, q2_list.{0..layers} and the state mask_valid_actuators (1 x G x G, ones).
  TwinCritic(ParameterSlab& slab, const TwinCriticConfig& config);
  // After allocate() and initialise(): the 0/1 mask (G x G, on the slab's device).
  void set_mask(const float* mask);
  const float* mask() const;

  struct Values {
    ConstTensor q1, q2;  // n x 1 x G x G each, valid until the next forward
  };
  // state: n x C x G x G; action: n x 1 x G x G.
  Values forward(const Context& ctx, ConstTensor state, ConstTensor action);
  // Gradients of the loss with respect to the last forward's Q1 and Q2. Accumulates the parameter
  // gradients unless skipped; returns d loss / d action (n x 1 x G x G) when asked, else an empty tensor.
  ConstTensor backward(const Context& ctx, ConstTensor q1_grad, ConstTensor q2_grad,
                       InputGrad action_grad = InputGrad::skip, ParamGrad param_grad = ParamGrad::accumulate);
  const TwinCriticConfig& config() const { return config_; }
  std::vector<const Conv2d*> convolutions() const;  // Q1's trunk and output, then Q2's

 private:
  struct Stack {
    std::unique_ptr<ConvReluStack> trunk;
    std::unique_ptr<Conv2d> out;
    ConstTensor trunk_out;
    TensorStorage q, out_grad;
  };
  ParameterSlab& slab_;
  TwinCriticConfig config_;
  int mask_ = -1;
  Stack stacks_[2];
  ChannelConcat concat_;
  ConstTensor input_;
  TensorStorage action_grad_;
};

// The kernels (public: CUDA device lambdas need named enclosing functions).
// out[i] = x[i] * mask[i % plane] for i < count (out may alias x).
void multiply_by_mask(const Context& ctx, int64_t count, int64_t plane, const float* x, const float* mask, float* out);

}  // namespace strehl::nn
