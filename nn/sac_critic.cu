#include "nn/sac_critic.h"

#include "kernels/launch.h"
#include "nn/elementwise.h"

namespace strehl::nn {

TwinCritic::TwinCritic(ParameterSlab& slab, const TwinCriticConfig& config) : slab_(slab), config_(config) {
  STREHL_REQUIRE(config.grid_px >= 1 && config.state_channels >= 1, "critic: grid of ", config.grid_px,
                 " px and ", config.state_channels, " state channels must be >= 1");
  const char* names[2] = {"q1_list", "q2_list"};
  for (int k = 0; k < 2; ++k) {
    Stack& s = stacks_[k];
    s.trunk = std::make_unique<ConvReluStack>(
        slab, names[k], ConvReluStackConfig{config.state_channels + 1, config.hidden, config.layers, config.tf32,
                                            config.measured, config.channels_last, false, config.bf16});
    Conv2dConfig head{config.hidden, 1, 3, 1, 1, true, Initialiser::xavier_uniform(), Initialiser::zeros(),
                      config.tf32, false, config.measured, config.channels_last};
    head.tf32_taps = config.tf32_heads;
    s.out = std::make_unique<Conv2d>(slab, std::string(names[k]) + "." + std::to_string(config.layers), head);
  }
  mask_ = slab.add_state("mask_valid_actuators", {1, config.grid_px, config.grid_px}, Initialiser::constant(1.f));
}

std::vector<const Conv2d*> TwinCritic::convolutions() const {
  std::vector<const Conv2d*> out;
  for (const Stack& s : stacks_) {
    for (const Conv2d* c : s.trunk->convolutions()) out.push_back(c);
    out.push_back(s.out.get());
  }
  return out;
}

void TwinCritic::set_mask(const float* mask) {
  slab_.context().copy_on_device(slab_.value(mask_), mask, sizeof(float) * config_.grid_px * config_.grid_px);
}

const float* TwinCritic::mask() const { return slab_.value(mask_); }

TwinCritic::Values TwinCritic::forward(const Context& ctx, ConstTensor state, ConstTensor action) {
  const int G = config_.grid_px;
  const Dims s = state.dims, a = action.dims, map{s.n, 1, G, G};
  STREHL_REQUIRE(s.n >= 1 && s.c == config_.state_channels && s.h == G && s.w == G && a == map,
                 "critic: state ", s.str(), " and action ", a.str(), " are not (n x ", config_.state_channels, " x ",
                 G, " x ", G, ") and (n x 1 x ", G, " x ", G, ")");
  input_ = concat_.forward(ctx, state, action);
  ConstTensor q[2];
  for (int k = 0; k < 2; ++k) {
    Stack& st = stacks_[k];
    st.trunk_out = st.trunk->forward(ctx, input_);
    ConstTensor raw = st.out->forward(ctx, st.trunk_out);
    Tensor out = st.q.resize(ctx, raw.dims);
    multiply_by_mask(ctx, raw.dims.count(), raw.dims.plane(), raw.data, mask(), out.data);
    q[k] = out;
  }
  return {q[0], q[1]};
}

ConstTensor TwinCritic::backward(const Context& ctx, ConstTensor q1_grad, ConstTensor q2_grad, InputGrad action_grad,
                                 ParamGrad param_grad) {
  const Dims q = stacks_[0].q.dims();
  STREHL_REQUIRE(input_.data && q1_grad.dims == q && q2_grad.dims == q, "critic backward: gradients ",
                 q1_grad.dims.str(), " and ", q2_grad.dims.str(), " do not match the last forward's Q ", q.str());
  const ConstTensor grads[2] = {q1_grad, q2_grad};
  ConstTensor action_grads[2];
  for (int k = 0; k < 2; ++k) {
    Stack& st = stacks_[k];
    Tensor g = st.out_grad.resize(ctx, q);
    multiply_by_mask(ctx, q.count(), q.plane(), grads[k].data, mask(), g.data);
    ConstTensor d = st.out->backward(ctx, st.trunk_out, g, InputGrad::compute, param_grad);
    if (action_grad == InputGrad::compute)  // the action channel only, not the state's
      action_grads[k] = st.trunk->input_channel_backward(ctx, d, config_.state_channels, param_grad);
    else
      st.trunk->backward(ctx, d, InputGrad::skip, param_grad);
  }
  if (action_grad == InputGrad::skip) return {};
  Tensor da = action_grad_.resize(ctx, q);
  add_tensors(ctx, action_grads[0], action_grads[1], da);
  return da;
}

void multiply_by_mask(const Context& ctx, int64_t count, int64_t plane, const float* x, const float* mask, float* out) {
  for_each(ctx, count, [=] STREHL_HD(int64_t i) { out[i] = x[i] * mask[i % plane]; });
}

}  // namespace strehl::nn
