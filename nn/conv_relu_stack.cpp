#include "nn/conv_relu_stack.h"

#include "nn/channels_last.h"

namespace strehl::nn {

ConvReluStack::ConvReluStack(ParameterSlab& slab, const std::string& prefix, const ConvReluStackConfig& config)
    : config_(config) {
  const ConvReluStackConfig& k = config;
  STREHL_REQUIRE(k.count >= 1 && k.width >= 1 && k.in_channels >= 1, "conv stack '", prefix, "': ", k.count,
                 " stages of width ", k.width, " on ", k.in_channels, " channels; all must be >= 1");
  STREHL_REQUIRE(!k.bf16 || (k.channels_last && k.width % 8 == 0), "conv stack '", prefix,
                 "': bf16 activations need the channels-last layout and a width that is a multiple of 8 (got ",
                 k.width, ")");
  for (int i = 0; i < k.count; ++i) {
    Stage s;
    Conv2dConfig c{i == 0 ? k.in_channels : k.width, k.width, 3, 1, 1, true, Initialiser::xavier_uniform(),
                   Initialiser::zeros(), k.tf32, true, k.measured, k.channels_last};
    c.small_batch_gemm = k.small_batch_gemm;
    s.conv = std::make_unique<Conv2d>(slab, prefix + "." + std::to_string(i), c);
    stages_.push_back(std::move(s));
  }
}

std::vector<const Conv2d*> ConvReluStack::convolutions() const {
  std::vector<const Conv2d*> out;
  for (const Stage& s : stages_) out.push_back(s.conv.get());
  return out;
}

bool ConvReluStack::runs_bf16(Dims x) const {
  return config_.bf16 && !(config_.small_batch_gemm && x.n <= Conv2dConfig::kSmallBatch);
}

ConstTensor ConvReluStack::forward_inference(const Context& ctx, ConstTensor x) {
  Dims d = x.dims;
  for (const Stage& s : stages_) {
    if (!s.conv->forward_is_im2col_gemm(ctx, d)) {
      const ConstTensor y = forward(ctx, x);
      last_inference_ = true;  // refused either way, so that a caller cannot come to rely on the fallback
      return y;
    }
    d = s.conv->output_dims(d);
  }
  last_bf16_ = false;
  last_inference_ = true;
  ChannelTransform input{};  // the stage before's bias and ReLU
  for (size_t i = 0; i < stages_.size(); ++i) {
    Stage& s = stages_[i];
    const bool last = i + 1 == stages_.size();
    s.input = s.output = {};
    x = s.conv->forward_transformed(ctx, x, input, last);
    input = s.conv->output_transform();
  }
  stages_.back().output = x;
  return x;
}

ConstTensor ConvReluStack::forward(const Context& ctx, ConstTensor x) {
  last_inference_ = false;
  last_bf16_ = runs_bf16(x.dims);
  if (last_bf16_) {
    const int stored = stages_[0].conv->bf16_input_channels();  // padded for cuDNN's tensor cores
    Bf16Tensor t = input_bf16_.resize(ctx, {x.dims.n, stored, x.dims.h, x.dims.w});
    nchw_to_nhwc_bfloat16(ctx, x.dims, x.data, stored, t.data);
    ConstBf16Tensor h = t;
    for (size_t i = 0; i + 1 < stages_.size(); ++i) {
      stages_[i].input_bf16 = h;
      h = stages_[i].conv->forward_bf16(ctx, h);
    }
    // the last stage writes the fp32 output its readers (the heads) take, in its epilogue
    Stage& last = stages_.back();
    last.input_bf16 = h;
    Tensor out = output_fp32_.resize(ctx, last.conv->output_dims(h.dims));
    last.conv->forward_bf16(ctx, h, out);
    last.output = out;
    return out;
  }
  if (config_.channels_last) {
    Tensor t = input_nhwc_.resize(ctx, x.dims);
    nchw_to_nhwc(ctx, x.dims, x.data, t.data);
    x = t;
  }
  for (Stage& s : stages_) {
    s.input = x;
    x = s.output = s.conv->forward(ctx, x);
  }
  return x;
}

void ConvReluStack::refuse_after_inference_forward() const {
  STREHL_REQUIRE(!last_inference_, "conv stack backward after forward_inference(), which may keep no stage outputs: "
                 "run forward() before a backward");
}

ConstTensor ConvReluStack::backward_to_first_stage(const Context& ctx, ConstTensor dy, ParamGrad param_grad) {
  STREHL_REQUIRE(stages_.back().output.data && dy.dims == stages_.back().output.dims,
                 "conv stack backward: gradient ", dy.dims.str(), " does not match the last forward's output ",
                 stages_.back().output.dims.str());
  for (int i = int(stages_.size()) - 1; i > 0; --i)
    dy = stages_[i].conv->backward(ctx, stages_[i].input, dy, InputGrad::compute, param_grad);
  return dy;
}

ConstBf16Tensor ConvReluStack::backward_to_first_stage_bf16(const Context& ctx, ConstTensor dy, ParamGrad param_grad) {
  STREHL_REQUIRE(stages_.back().output.data && dy.dims == stages_.back().output.dims,
                 "conv stack backward: gradient ", dy.dims.str(), " does not match the last forward's output ",
                 stages_.back().output.dims.str());
  if (stages_.size() == 1) return {};  // the first stage is the last: it takes dy in fp32 (below)
  const Stage& last = stages_.back();
  ConstBf16Tensor h = last.conv->backward_bf16(ctx, last.input_bf16, last.output, dy, InputGrad::compute, param_grad);
  for (int i = int(stages_.size()) - 2; i > 0; --i)
    h = stages_[i].conv->backward_bf16(ctx, stages_[i].input_bf16, h, InputGrad::compute, param_grad);
  return h;
}

ConstTensor ConvReluStack::backward(const Context& ctx, ConstTensor dy, InputGrad input_grad, ParamGrad param_grad) {
  refuse_after_inference_forward();
  if (last_bf16_) {
    const ConstBf16Tensor h = backward_to_first_stage_bf16(ctx, dy, param_grad);
    const Stage& first = stages_[0];
    const ConstBf16Tensor dx =
        stages_.size() == 1
            ? first.conv->backward_bf16(ctx, first.input_bf16, first.output, dy, input_grad, param_grad)
            : first.conv->backward_bf16(ctx, first.input_bf16, h, input_grad, param_grad);
    if (!dx.data) return {};
    Tensor t = input_grad_nchw_.resize(ctx, {dx.dims.n, config_.in_channels, dx.dims.h, dx.dims.w});
    nhwc_bfloat16_to_nchw(ctx, t.dims, dx.dims.c, dx.data, t.data);  // without the padding channels
    return t;
  }
  dy = backward_to_first_stage(ctx, dy, param_grad);
  dy = stages_[0].conv->backward(ctx, stages_[0].input, dy, input_grad, param_grad);
  if (config_.channels_last && dy.data) {
    Tensor t = input_grad_nchw_.resize(ctx, dy.dims);
    nhwc_to_nchw(ctx, dy.dims, dy.data, t.data);
    dy = t;
  }
  return dy;
}

ConstTensor ConvReluStack::input_channel_backward(const Context& ctx, ConstTensor dy, int channel, ParamGrad param_grad) {
  refuse_after_inference_forward();
  if (last_bf16_) {
    const ConstBf16Tensor h = backward_to_first_stage_bf16(ctx, dy, param_grad);
    const Stage& first = stages_[0];
    return stages_.size() == 1
               ? first.conv->input_channel_backward_bf16(ctx, first.input_bf16, first.output, dy, channel, param_grad)
               : first.conv->input_channel_backward_bf16(ctx, first.input_bf16, h, channel, param_grad);
  }
  dy = backward_to_first_stage(ctx, dy, param_grad);
  return stages_[0].conv->input_channel_backward(ctx, stages_[0].input, dy, channel, param_grad);  // 1 channel: any layout
}

}  // namespace strehl::nn
