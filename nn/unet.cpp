#include "nn/unet.h"

#include "engine/core/env_switch.h"
#include "nn/live_taps.h"

namespace strehl::nn {

UNet::UNet(ParameterSlab& slab, const UNetConfig& config) : config_(config) {
  const int levels = config.levels;
  STREHL_REQUIRE(levels >= 2 && levels <= 10, "U-Net levels must be in 2..10, got ", levels);
  STREHL_REQUIRE(config.in_channels > 0 && config.out_channels > 0 && config.base_width > 0,
                 "U-Net channels and base width must be > 0");
  down_.resize(levels);
  up_.resize(levels);
  gradient_sums_.resize(levels);
  for (int i = 0; i < levels; ++i) {
    const std::string name = "down." + std::to_string(i);
    Down& d = down_[i];
    const int in = i == 0 ? config.in_channels : config.width(i - 1);
    if (i > 0) d.leaky_relu = std::make_unique<ElementwiseActivation>(ElementwiseActivation::leaky_relu(kLeakySlope));
    d.conv = std::make_unique<Conv2d>(slab, name + ".conv", Conv2dConfig{in, config.width(i), 4, 2, 1, false, conv_init(), Initialiser::zeros(), config.tf32, false, config.measured, false, config.gemm, config.bf16, config.streamed});
    if (i > 0 && i < levels - 1) d.bn = std::make_unique<BatchNorm2d>(slab, name + ".bn", config.width(i), batch_norm_init());
  }
  for (int i = 0; i < levels; ++i) {
    const std::string name = "up." + std::to_string(i);
    Up& u = up_[i];
    const bool innermost = i == levels - 1, outermost = i == 0;
    const int in = innermost ? config.width(i) : 2 * config.width(i);
    const int out = outermost ? config.out_channels : config.width(i - 1);
    if (!innermost) u.concat = std::make_unique<ChannelConcat>();
    u.relu = std::make_unique<ElementwiseActivation>(ElementwiseActivation::relu());
    u.conv = std::make_unique<ConvTranspose2d>(slab, name + ".conv",
                                               Conv2dConfig{in, out, 4, 2, 1, outermost, conv_init(), Initialiser::zeros(), config.tf32, false, config.measured, false, config.gemm, config.bf16, config.streamed});
    if (outermost) u.tanh = std::make_unique<ElementwiseActivation>(ElementwiseActivation::tanh());
    else u.bn = std::make_unique<BatchNorm2d>(slab, name + ".bn", out, batch_norm_init());
  }
}

void UNet::set_training(bool training) {
  training_ = training;
  for (Down& d : down_)
    if (d.bn) d.bn->set_training(training);
  for (Up& u : up_)
    if (u.bn) u.bn->set_training(training);
}

void UNet::prepare_inference(const Context& ctx, int input_size) {
  if (config_.bf16 || config_.streamed) {
    for (Down& d : down_) d.conv->prepare_inference(ctx);
    for (Up& u : up_) u.conv->prepare_inference(ctx);
  }
  for (Down& d : down_) d.implicit.reset();
  for (Up& u : up_) u.implicit.reset();
  static const bool live_taps_on = env_switch(kLiveTaps);
  if (live_taps_on && ctx.on_gpu() && config_.gemm && input_size > 0) prepare_live_innermost(ctx, input_size);
  if (!config_.implicit || input_size <= 0) return;
  const int levels = config_.levels;
  STREHL_REQUIRE(input_size % (1 << levels) == 0, "U-Net implicit levels: input size ", input_size,
                 " is not a multiple of 2^levels = ", 1 << levels);
  auto prepare = [&](std::unique_ptr<ImplicitConvolution>& slot, ImplicitKind kind, const Conv2dConfig& c, int size,
                     const float* weight) {
    const ImplicitLayer layer{kind, c.in_channels, c.out_channels, size};
    if (!layer.size_supported()) return;
    slot = std::make_unique<ImplicitConvolution>(layer);
    slot->prepare(ctx, weight, config_.bf16);
  };
  for (int i = 0; i < levels; ++i) {
    prepare(down_[i].implicit, ImplicitKind::down, down_[i].conv->config(), input_size >> i, down_[i].conv->weight_values());
    prepare(up_[i].implicit, ImplicitKind::up, up_[i].conv->config(), input_size >> (i + 1), up_[i].conv->weight_values());
  }
}

void UNet::prepare_live_innermost(const Context& ctx, int input_size) {
  const int levels = config_.levels, image = input_size >> (levels - 1);  // the innermost down layer's input size
  if (input_size % (1 << levels) != 0) return;
  Conv2d& down = *down_.back().conv;
  ConvTranspose2d& up = *up_.back().conv;
  const Conv2dConfig& c = down.config();
  const LiveTaps taps = live_taps(image, image / 2, c.kernel, c.stride, c.padding);
  if (!taps.trims()) return;
  if (!live_ || live_->input_size != input_size) {  // kept otherwise: CUDA graphs hold its weights' addresses
    live_ = std::make_unique<LiveInnermost>();
    live_->input_size = input_size;
    auto trimmed = [&](Conv2dConfig t) {
      t.kernel = taps.count, t.padding -= taps.first;
      return t;
    };
    live_->down = std::make_unique<Conv2d>(live_->slab, "down.live", trimmed(c));
    live_->up = std::make_unique<ConvTranspose2d>(live_->slab, "up.live", trimmed(up.config()));
    live_->slab.allocate(ctx);
  }
  const Conv2dConfig& u = up.config();
  ParameterSlab& slab = live_->slab;
  copy_live_taps(ctx, int64_t(c.out_channels) * c.in_channels, c.kernel, taps, down.weight_values(),
                 slab.value(slab.find("down.live.weight")));
  copy_live_taps(ctx, int64_t(u.in_channels) * u.out_channels, u.kernel, taps, up.weight_values(),
                 slab.value(slab.find("up.live.weight")));
  live_->down->prepare_inference(ctx);
  live_->up->prepare_inference(ctx);
}

namespace {
// A level by its implicit kernel into `storage`.
Tensor implicit_level(const Context& ctx, ImplicitConvolution& conv, TensorStorage& storage, const ImplicitInput& in,
                      const ChannelTransform& out) {
  const ImplicitLayer& l = conv.layer();
  Tensor y = storage.resize(ctx, {1, l.out_channels, l.out_size(), l.out_size()});
  conv.forward(ctx, in, out, y.data);
  return y;
}
}  // namespace

std::string UNet::implicit_levels() const {
  std::string out;
  for (size_t i = 0; i < down_.size(); ++i)
    if (down_[i].ran_implicit) out += (out.empty() ? "down." : " down.") + std::to_string(i);
  for (size_t i = up_.size(); i-- > 0;)
    if (up_[i].ran_implicit) out += (out.empty() ? "up." : " up.") + std::to_string(i);
  return out;
}

ConstTensor UNet::forward(const Context& ctx, ConstTensor x, const std::function<void()>& midway) {
  const int levels = config_.levels, multiple = 1 << levels;
  STREHL_REQUIRE(x.dims.c == config_.in_channels && x.dims.n > 0 && x.dims.h > 0 && x.dims.w > 0 &&
                     x.dims.h % multiple == 0 && x.dims.w % multiple == 0,
                 "U-Net input ", x.dims.str(), ": expected (n x ", config_.in_channels, " x h x w) with h and w multiples of ",
                 multiple);
  input_ = x;
  for (Down& d : down_) d.ran_implicit = false;
  for (Up& u : up_) u.ran_implicit = false;
  last_was_fused_ = fused_inference();
  if (last_was_fused_) return fused_forward(ctx, x, midway);
  ConstTensor t = x;
  for (int i = 0; i < levels; ++i) {
    Down& d = down_[i];
    d.input = d.leaky_relu ? d.leaky_relu->forward(ctx, t) : t;
    d.conv_out = d.conv->forward(ctx, d.input);
    d.out = d.bn ? d.bn->forward(ctx, d.conv_out) : d.conv_out;
    t = d.out;
  }
  for (int i = levels - 1; i >= 0; --i) {
    Up& u = up_[i];
    u.input = u.concat ? u.concat->forward(ctx, down_[i].out, up_[i + 1].out) : down_[i].out;
    u.relu_out = u.relu->forward(ctx, u.input);
    u.conv_out = u.conv->forward(ctx, u.relu_out);
    u.out = u.bn ? u.bn->forward(ctx, u.conv_out) : u.tanh->forward(ctx, u.conv_out);
    if (midway && i == midway_level()) midway();
  }
  return up_[0].out;
}

// Down: each level's convolution alone (conv_out), its BatchNorm and the next LeakyReLU applied by
// the next level's im2col. Up: the transposed convolution's operand is ReLU(concat of the skip's
// BatchNorm output and the deeper level's output), built by one kernel, then the GEMM and col2im with
// this level's BatchNorm (or bias and tanh) inside. Where the streamed kernel takes a level (the deep ones), it
// gathers the im2col itself (STREHL_STREAMED_GATHER_IM2COL, on) and, with STREHL_STREAMED_GATHER_CONCAT=1, the concat
// (gathered_operand.h). With STREHL_CONCAT_COL2IM (on) a level below the top leaves its output as its columns and the
// next level's concat sums their taps as it reads them (Col2imImage): no col2im kernel between them.
ConstTensor UNet::fused_forward(const Context& ctx, ConstTensor x, const std::function<void()>& midway) {
  const int levels = config_.levels;
  auto skip_norm = [&](int i) { return down_[i].bn ? down_[i].bn->eval_transform() : ChannelTransform{}; };
  // The innermost level's layers trimmed to their live taps, where prepared for this input (STREHL_LIVE_TAPS).
  const bool live = live_ && x.dims.h == live_->input_size && x.dims.w == live_->input_size;
  ConstTensor t = x;
  for (int i = 0; i < levels; ++i) {
    Down& d = down_[i];
    const ChannelTransform in = i == 0 ? ChannelTransform{} : skip_norm(i - 1).with_op(PointwiseOp::leaky_relu, kLeakySlope);
    d.ran_implicit = d.implicit && d.implicit->takes(t.dims);
    Conv2d& conv = live && i == levels - 1 ? *live_->down : *d.conv;
    d.conv_out = d.ran_implicit ? implicit_level(ctx, *d.implicit, d.implicit_out, {t.data, t.dims.c, in, nullptr, {}}, {})
                                : conv.forward_inference(ctx, t, in);
    d.input = d.out = {};  // not materialised
    t = d.conv_out;
  }
  const ChannelTransform relu = ChannelTransform{}.with_op(PointwiseOp::relu);
  static const bool concat_col2im = env_switch(kConcatCol2im);
  Col2imImage deeper_columns{};  // the deeper level's output, where it is left as columns (empty: stored)
  for (int i = levels - 1; i >= 0; --i) {
    Up& u = up_[i];
    const ConstTensor a = down_[i].conv_out, b = u.concat ? up_[i + 1].out : ConstTensor{};
    const int cb = !u.concat ? 0 : !deeper_columns.empty() ? deeper_columns.geo.c : b.dims.c;
    const Dims in{a.dims.n, a.dims.c + cb, a.dims.h, a.dims.w};
    const ChannelTransform ta = skip_norm(i).with_op(PointwiseOp::relu);
    const ChannelTransform out = u.bn ? u.bn->eval_transform() : ChannelTransform{}.with_op(PointwiseOp::tanh);
    u.input = u.relu_out = u.conv_out = {};
    u.ran_implicit = u.implicit && u.implicit->takes(in) && deeper_columns.empty();
    if (u.ran_implicit) {
      ChannelTransform written = out;
      if (!u.bn) written.bias = u.conv->bias_values();  // the output layer: bias, then tanh
      u.out = implicit_level(ctx, *u.implicit, u.implicit_out, {a.data, a.dims.c, ta, b.data, relu}, written);
      if (midway && i == midway_level()) midway();
      continue;
    }
    const ConcatOperand operand = !deeper_columns.empty()
                                      ? ConcatOperand(in.n, int(in.plane()), a.data, a.dims.c, ta, deeper_columns, relu)
                                      : ConcatOperand(in.n, int(in.plane()), a.data, a.dims.c, ta, b.data, cb, relu);
    // The next level reads this one's output from its columns unless it runs its implicit kernel, which reads it stored.
    const bool leave_columns = concat_col2im && i > 0 && !up_[i - 1].implicit;
    deeper_columns = {};
    u.out = {};
    ConvTranspose2d& conv = live && i == levels - 1 ? *live_->up : *u.conv;
    if (leave_columns) deeper_columns = conv.forward_inference_columns(ctx, in, operand, out);
    else u.out = conv.forward_inference(ctx, in, operand, out);
    if (midway && i == midway_level()) midway();
  }
  return up_[0].out;
}

void UNet::backward(const Context& ctx, ConstTensor dy) {
  const int levels = config_.levels;
  STREHL_REQUIRE(!last_was_fused_, "U-Net backward after the fused inference forward: train with set_training(true) "
                 "or UNetConfig::fused = false");
  STREHL_REQUIRE(up_[0].out.data && dy.dims == up_[0].out.dims, "U-Net backward: gradient ", dy.dims.str(),
                 " does not match the last forward's output ", up_[0].out.dims.str());
  // Up the path in reverse: each level hands the deeper level its share and keeps the skip's.
  std::vector<ConstTensor> skip_grad(levels);
  ConstTensor g = dy;
  for (int i = 0; i < levels; ++i) {
    Up& u = up_[i];
    g = u.bn ? u.bn->backward(ctx, u.conv_out, g) : u.tanh->backward(ctx, u.conv_out, g);
    g = u.conv->backward(ctx, u.relu_out, g);
    g = u.relu->backward(ctx, u.input, g);
    if (u.concat) std::tie(skip_grad[i], g) = u.concat->backward(ctx, g);
    else skip_grad[i] = g;
  }
  // Down the path in reverse: a level's output feeds its skip and the next level down.
  ConstTensor from_deeper{};
  for (int i = levels - 1; i >= 0; --i) {
    Down& d = down_[i];
    ConstTensor total = skip_grad[i];
    if (from_deeper.data) {
      Tensor sum = gradient_sums_[i].resize(ctx, total.dims);
      add_tensors(ctx, total, from_deeper, sum);
      total = sum;
    }
    ConstTensor gc = d.bn ? d.bn->backward(ctx, d.conv_out, total) : total;
    ConstTensor ga = d.conv->backward(ctx, d.input, gc, i == 0 ? InputGrad::skip : InputGrad::compute);
    if (i > 0) from_deeper = d.leaky_relu->backward(ctx, down_[i - 1].out, ga);
  }
}

}  // namespace strehl::nn
