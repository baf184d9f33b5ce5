#include "nn/conv2d.h"

#include "engine/core/env_switch.h"
#include "engine/core/gemm.h"
#include "nn/channel_bias.h"
#include "nn/channels_last.h"
#include "nn/elementwise.h"
#include "nn/im2col.h"
#include "nn/streamed_gemm.h"
#include "nn/tiled_conv3x3.h"
#include "nn/tiled_down_conv.h"

namespace strehl::nn {

Conv2d::Conv2d(ParameterSlab& slab, const std::string& name, const Conv2dConfig& config)
    : slab_(slab), config_(config) {
  const Conv2dConfig& c = config;
  STREHL_REQUIRE(c.in_channels > 0 && c.out_channels > 0 && c.kernel > 0 && c.stride > 0 && c.padding >= 0,
                 "conv '", name, "': channels, kernel and stride must be > 0 and padding >= 0 (got in ", c.in_channels,
                 ", out ", c.out_channels, ", kernel ", c.kernel, ", stride ", c.stride, ", padding ", c.padding, ")");
  weight_ = slab.add_parameter(name + ".weight", {c.out_channels, c.in_channels, c.kernel, c.kernel}, c.weight_init);
  if (c.bias) bias_ = slab.add_parameter(name + ".bias", {c.out_channels}, c.bias_init);
  STREHL_REQUIRE(!(c.bf16 || c.streamed) || (c.gemm && !c.channels_last), "conv '", name,
                 "': bf16 and streamed forwards need the GEMM formulation (gemm) on NCHW activations");
}

void Conv2d::prepare_inference(const Context& ctx) {
  if (config_.bf16) copy_to_bfloat16(ctx, slab_.tensor(weight_).shape.count(), slab_.value(weight_), weight_bf16_);
  static const bool tiled_down = env_switch(kTiledDownConv);
  const Conv2dConfig& c = config_;
  if (tiled_down && ctx.on_gpu() && !c.bf16 && !c.tf32 && c.kernel == 4 && c.stride == 2 && c.padding == 1 &&
      c.in_channels <= TiledDownConvGeometry::kConv2dMaxChannels && TiledDownConvGeometry{c.in_channels, 4, 4, c.out_channels}.fits()) {
    weight_tiled_down_ = Buffer<float>(ctx, slab_.tensor(weight_).shape);
    lay_out_down_weights(ctx, c.out_channels, c.in_channels, slab_.value(weight_), weight_tiled_down_.data());
  }
  prepared_ = true;
}

void Conv2d::check_input(Dims x) const {
  STREHL_REQUIRE(x.c == config_.in_channels, "conv '", slab_.tensor(weight_).name, "' expects ", config_.in_channels,
                 " input channels, got an input of shape ", x.str());
  STREHL_REQUIRE(x.n > 0 && x.h + 2 * config_.padding >= config_.kernel && x.w + 2 * config_.padding >= config_.kernel,
                 "conv '", slab_.tensor(weight_).name, "': input ", x.str(), " is smaller than the kernel ",
                 config_.kernel);
}

ConvolutionShape Conv2d::shape(Dims x) const {
  return {x, config_.out_channels, config_.kernel, config_.kernel, config_.stride, config_.padding, config_.tf32,
          config_.channels_last, config_.measured};
}

Dims Conv2d::output_dims(Dims input) const { return shape(input).output(); }

void Conv2d::gemm_forward(const Context& ctx, ConstTensor x, float* y, const ChannelTransform& input,
                          const float* weight) {
  const ConvGeometry g{x.dims.n, x.dims.c, x.dims.h, x.dims.w, config_.kernel, config_.kernel, config_.stride,
                       config_.padding};
  const int64_t rows = g.rows(), cols = g.columns();
  const Dims yd = output_dims(x.dims);
  // Scratch: the columns (rows x cols, float or bf16), the product (out, n, oh, ow) when batch > 1
  // (at batch 1 that is already NCHW, so the product lands in y), the streamed product's partial sums.
  const int out = config_.out_channels;
  const size_t column_bytes = aligned_bytes((config_.bf16 ? sizeof(bfloat16_bits) : sizeof(float)) * rows * cols);
  const size_t result_bytes = aligned_bytes(sizeof(float) * out * cols);
  const size_t partial_bytes = config_.streamed ? streamed_gemm_workspace_bytes(ctx, out, int(cols), int(rows)) : 0;
  char* work = static_cast<char*>(ctx.scratch(column_bytes + result_bytes + partial_bytes));
  float* result = yd.n == 1 ? y : reinterpret_cast<float*>(work + column_bytes);
  void* partials = work + column_bytes + result_bytes;
  // result (out x cols) = w (out x rows) * columns (rows x cols); in fp32 the streamed kernel gathers the columns
  // itself where it takes the shape, else (and in bf16, where that measured slower: env_switch.h) im2col writes them.
  static const bool gather_switch = env_switch(kStreamedGatherIm2col);
  const bool gather = config_.streamed && gather_switch && !config_.bf16;
  const Im2colOperand gathered(g, x.data, input);
  if (config_.bf16) {
    STREHL_REQUIRE(prepared_, "conv '", slab_.tensor(weight_).name, "': bf16 forward before prepare_inference()");
    const bfloat16_bits* w = weight_bf16_.data();
    if (!(gather && streamed_gemm_gathered(ctx, out, w, gathered, result, partials, streamed_counts_))) {
      auto* columns = reinterpret_cast<bfloat16_bits*>(work);
      im2col(ctx, g, x.data, columns, input);
      weight_product(ctx, streamed_counts(), out, int(cols), int(rows), w, columns, result, partials);
    }
  } else {
    const float* w = weight ? weight : slab_.value(weight_);
    if (!(gather && streamed_gemm_gathered(ctx, out, w, gathered, result, partials, streamed_counts_))) {
      auto* columns = reinterpret_cast<float*>(work);
      im2col(ctx, g, x.data, columns, input);
      weight_product(ctx, streamed_counts(), out, int(cols), int(rows), w, columns, result, partials, gemm_on_tf32());
    }
  }
  if (yd.n > 1) cnhw_to_nchw(ctx, yd.n, yd.c, yd.plane(), result, y);
}

void Conv2d::gemm_backward(const Context& ctx, ConstTensor x, ConstTensor dy, float* dw, float* dx,
                          const float* weight) {
  const ConvGeometry g{x.dims.n, x.dims.c, x.dims.h, x.dims.w, config_.kernel, config_.kernel, config_.stride,
                       config_.padding};
  const int64_t rows = g.rows(), cols = g.columns();
  const int out = config_.out_channels;
  float* columns = static_cast<float*>(ctx.scratch(sizeof(float) * (rows + out) * cols));
  float* dy_cnhw = columns + rows * cols;
  nchw_to_cnhw(ctx, dy.dims.n, out, dy.dims.plane(), dy.data, dy_cnhw);
  if (dw) {
    im2col(ctx, g, x.data, columns);
    // dw (out x rows) += dy (out x cols) * columns^T
    gemm_in_math(ctx, gemm_on_tf32(), Transpose::yes, Transpose::no, int(rows), out, int(cols), 1.f, columns, int(cols),
                 dy_cnhw, int(cols), 1.f, dw, int(rows));
  }
  if (!dx) return;
  // d columns (rows x cols) = w^T (rows x out) * dy (out x cols), into the columns' space
  gemm_in_math(ctx, gemm_on_tf32(), Transpose::no, Transpose::yes, int(cols), int(rows), out, 1.f, dy_cnhw, int(cols),
               weight ? weight : slab_.value(weight_), int(rows), 0.f, columns, int(cols));
  col2im(ctx, g, columns, dx);
}

const float* Conv2d::cudnn_weight(const Context& ctx) {
  if (!config_.channels_last) return slab_.value(weight_);
  const Conv2dConfig& c = config_;
  Tensor krsc = weight_krsc_.resize(ctx, {c.out_channels, c.kernel, c.kernel, c.in_channels});
  kcrs_to_krsc(ctx, c.out_channels, c.in_channels, c.kernel, c.kernel, slab_.value(weight_), krsc.data);
  return krsc.data;
}

ConstTensor Conv2d::forward(const Context& ctx, ConstTensor x) {
  check_input(x.dims);
  Tensor y = output_.resize(ctx, output_dims(x.dims));
  const bool last = config_.channels_last;
  // A small batch on the GPU: im2col + GEMM (one-channel layers: the tap convolution), or with STREHL_DIRECT_CONV=1
  // the direct kernel (off by default: its first two versions were slower on the H100, the second by 47 us a
  // critical path; the third is not yet timed; profiling/results/critical_path_h100.md).
  static const bool direct_on = env_switch(kDirectConvolution);
  const bool small_batch = config_.small_batch_gemm && x.dims.n <= Conv2dConfig::kSmallBatch;
  const float* bias = bias_ >= 0 ? slab_.value(bias_) : nullptr;
  static const bool implicit_on = env_switch(kImplicitConvolution);
  if (ctx.on_gpu() && small_batch && implicit_on && implicit_forward(ctx, x, bias, y)) return y;
  if (ctx.on_gpu() && small_batch && direct_on) {
    const Conv2dConfig& c = config_;
    const DirectConvGeometry g{x.dims.n, x.dims.c, x.dims.h, x.dims.w, c.out_channels, c.kernel, c.stride, c.padding,
                               last};
    direct_conv_forward(ctx, g, x.data, slab_.value(weight_), bias, c.relu, y.data);
    return y;
  }
  if (uses_tiled(ctx, x.dims)) {
    tiled_conv3x3_forward(ctx, tiled_geometry(x.dims), x.data, slab_.value(weight_), {bias, config_.relu}, y.data);
    return y;
  }
  thin_forward_ = uses_thin(ctx, x.dims);
  if (thin_forward_) {
    thin_conv_forward(ctx, thin_geometry(x.dims), x.data, slab_.value(weight_), bias, config_.relu, y.data);
    return y;
  }
  if (uses_taps(ctx)) {
    const TapGeometry g = tap_geometry(x.dims);
    tap_conv_forward(ctx, g, x.data, slab_.value(weight_), nullptr,
                     taps_.resize(ctx, {g.n, g.kernel * g.kernel, g.h, g.w}).data, y.data);
  } else if (ctx.on_gpu() && !gemm_formulation() && !small_batch) {
    cudnn_.prepare(ctx, shape(x.dims));
    const float* w = cudnn_weight(ctx);
    if (config_.relu && bias) {
      // The fused call reads y as its residual input z, scaled by 0: y must not hold NaN from before.
      if (y.data != fused_output_) ctx.fill_zero(y.data, sizeof(float) * y.dims.count());
      fused_output_ = y.data;
      if (cudnn_.forward_bias_relu(ctx, x.data, w, bias, y.data)) return y;
    }
    cudnn_.forward(ctx, x.data, w, y.data, 0.f);
  } else if (last) {  // the GEMM formulation in NCHW between two layout copies
    Tensor xc = cpu_input_.resize(ctx, x.dims), yc = cpu_output_.resize(ctx, y.dims);
    nhwc_to_nchw(ctx, x.dims, x.data, xc.data);
    gemm_forward(ctx, xc, yc.data);
    nchw_to_nhwc(ctx, y.dims, yc.data, y.data);
  } else {
    gemm_forward(ctx, x, y.data);
  }
  add_own_output(ctx, y, bias, last);
  return y;
}

bool Conv2d::forward_masked_tanh(const Context& ctx, ConstTensor x, const float* scale, Tensor y) {
  check_input(x.dims);
  STREHL_REQUIRE(!config_.relu && y.dims == output_dims(x.dims), "conv '", slab_.tensor(weight_).name,
                 "': forward_masked_tanh() of ", x.dims.str(), " into ", y.dims.str(), " (a layer without ReLU, into its output's shape)");
  if (!uses_tiled(ctx, x.dims)) return false;
  tiled_conv3x3_forward(ctx, tiled_geometry(x.dims), x.data, slab_.value(weight_),
                        {bias_ >= 0 ? slab_.value(bias_) : nullptr, false, scale}, y.data);
  return true;
}

bool Conv2d::uses_thin(const Context& ctx, Dims x) const {
  static const bool on = env_switch(kThinConvolution);
  const Conv2dConfig& c = config_;
  const bool small_batch = c.small_batch_gemm && x.n <= Conv2dConfig::kSmallBatch;
  return on && ctx.on_gpu() && !c.tf32 && !c.channels_last && !c.gemm && !small_batch && c.kernel == 3 &&
         c.stride == 1 && c.padding == 1 && thin_geometry(x).fits();
}

bool Conv2d::uses_tiled(const Context& ctx, Dims x) const {
  static const bool on = env_switch(kTiledConv3x3);
  const Conv2dConfig& c = config_;
  const bool small_batch = c.small_batch_gemm && x.n <= Conv2dConfig::kSmallBatch;
  return on && ctx.on_gpu() && small_batch && !c.tf32 && !c.channels_last && !c.bf16 && c.kernel == 3 && c.stride == 1 &&
         c.padding == 1 && tiled_geometry(x).fits();
}

bool Conv2d::implicit_forward(const Context& ctx, ConstTensor x, const float* bias, Tensor y) {
  const Conv2dConfig& c = config_;
  const ImplicitLayer layer{ImplicitKind::same, c.in_channels, c.out_channels, x.dims.h, c.channels_last};
  if (x.dims.n != 1 || c.kernel != 3 || c.stride != 1 || c.padding != 1 || x.dims.h != x.dims.w ||
      !layer.size_supported())
    return false;
  if (!implicit_ || !implicit_->takes(x.dims)) {  // the weights are read in place: no copy to refresh
    implicit_ = std::make_unique<ImplicitConvolution>(layer);
    implicit_->prepare(ctx, slab_.value(weight_), false);
  }
  ChannelTransform out;
  out.bias = bias;
  if (c.relu) out.op = PointwiseOp::relu;
  implicit_->forward(ctx, {x.data, c.in_channels, {}, nullptr, {}}, out, y.data);
  return true;
}

bool Conv2d::forward_is_im2col_gemm(const Context& ctx, Dims x) const {
  const bool small_batch = config_.small_batch_gemm && x.n <= Conv2dConfig::kSmallBatch;
  if (config_.channels_last || config_.bf16 || uses_taps(ctx) || uses_thin(ctx, x)) return false;
  if (!ctx.on_gpu()) return true;
  static const bool direct_on = env_switch(kDirectConvolution), implicit_on = env_switch(kImplicitConvolution);
  return small_batch ? !direct_on && !implicit_on && !uses_tiled(ctx, x) : gemm_formulation();
}

ConstTensor Conv2d::forward_transformed(const Context& ctx, ConstTensor x, const ChannelTransform& input,
                                        bool own_output) {
  STREHL_REQUIRE(forward_is_im2col_gemm(ctx, x.dims), "conv '", slab_.tensor(weight_).name,
                 "': forward_transformed() of ", x.dims.str(), " where the forward is not im2col + GEMM");
  check_input(x.dims);
  Tensor y = output_.resize(ctx, output_dims(x.dims));
  gemm_forward(ctx, x, y.data, input);
  if (own_output) add_own_output(ctx, y, bias_ >= 0 ? slab_.value(bias_) : nullptr, false);
  return y;
}

void Conv2d::add_own_output(const Context& ctx, Tensor y, const float* bias, bool channels_last) const {
  if (config_.relu)
    add_channel_bias_relu(ctx, y, bias, channels_last);
  else if (bias)
    add_channel_bias(ctx, y, bias, channels_last);
}

ChannelTransform Conv2d::output_transform() const {
  ChannelTransform t;
  if (bias_ >= 0) t.bias = slab_.value(bias_);
  return config_.relu ? t.with_op(PointwiseOp::relu) : t;
}

ConstTensor Conv2d::forward_inference(const Context& ctx, ConstTensor x, const ChannelTransform& input) {
  STREHL_REQUIRE(config_.gemm && !config_.channels_last && !config_.relu && bias_ < 0 && !uses_taps(ctx), "conv '",
                 slab_.tensor(weight_).name, "': the fused inference forward is for NCHW GEMM layers without bias or ReLU");
  check_input(x.dims);
  Tensor y = output_.resize(ctx, output_dims(x.dims));
  const TiledDownConvGeometry down{x.dims.c, x.dims.h, x.dims.w, config_.out_channels};
  if (uses_tiled_down(ctx, x))
    tiled_down_conv_forward(ctx, down, x.data, slab_.value(weight_), weight_tiled_down_.data(), input, y.data);
  else
    gemm_forward(ctx, x, y.data, input);
  return y;
}

bool Conv2d::uses_tiled_down(const Context& ctx, ConstTensor x) const {
  static const bool on = env_switch(kTiledDownConv);
  const Conv2dConfig& c = config_;
  const TiledDownConvGeometry g{x.dims.c, x.dims.h, x.dims.w, c.out_channels};
  // not where the streamed product takes the level (at most kStreamedMaxColumns pixels out: the deep levels)
  const bool streamed_level = c.streamed && int64_t(g.out_h()) * g.out_w() <= kStreamedMaxColumns;
  return on && weight_tiled_down_.data() && ctx.on_gpu() && x.dims.n == 1 && !c.channels_last && !streamed_level &&
         g.fits() && reinterpret_cast<uintptr_t>(x.data) % 16 == 0;
}

std::string Conv2d::describe_plan() const {
  std::string name = slab_.tensor(weight_).name;
  name = name.substr(0, name.rfind(".weight"));
  if (thin_forward_) return name + ": thin convolution (our forward and weight gradient), bwd-data by cuDNN where asked";
  return name + ": " + (tap_shaped() ? "tap convolution (GPU: a GEMM and a tap sum)" : cudnn_.describe());
}

ConstTensor Conv2d::output_gradient(const Context& ctx, ConstTensor x, ConstTensor dy, bool params) {
  check_input(x.dims);
  STREHL_REQUIRE(dy.dims == output_dims(x.dims), "conv '", slab_.tensor(weight_).name, "': output gradient ",
                 dy.dims.str(), " does not match the output ", output_dims(x.dims).str());
  const bool last = config_.channels_last;
  float* db = params && bias_ >= 0 ? slab_.grad(bias_) : nullptr;
  if (config_.relu) {
    // through the fused ReLU, masked by the last forward's output (on the GPU with the bias sums in the same pass)
    STREHL_REQUIRE(output_.dims() == dy.dims, "conv '", slab_.tensor(weight_).name,
                   "': backward without a forward of the same shape ", dy.dims.str());
    Tensor dz = relu_grad_.resize(ctx, dy.dims);
    if (db && relu_gradient_with_channel_sums(ctx, output_.view(), dy, dz, db, last)) return dz;
    relu_gradient_from_output(ctx, output_.view(), dy, dz);
    dy = dz;
  }
  if (!db) return dy;
  if (last && dy.dims.c > 1) {
    const int64_t rows = dy.dims.count() / dy.dims.c;
    if (ones_.dims().count() != rows) fill_ones(ctx, ones_.resize(ctx, {1, 1, 1, int(rows)}));
    accumulate_channel_sums_channels_last(ctx, dy, ones_.view().data, db);
  } else {
    accumulate_channel_sums(ctx, dy, db);
  }
  return dy;
}

ConstTensor Conv2d::backward(const Context& ctx, ConstTensor x, ConstTensor dy, InputGrad input_grad,
                             ParamGrad param_grad) {
  dy = output_gradient(ctx, x, dy, param_grad == ParamGrad::accumulate);
  Tensor dx{};
  if (input_grad == InputGrad::compute) dx = input_grad_.resize(ctx, x.dims);
  gradients(ctx, x, dy, param_grad == ParamGrad::accumulate, dx);
  return dx;
}

ConstTensor Conv2d::input_channel_backward(const Context& ctx, ConstTensor x, ConstTensor dy, int channel,
                                           ParamGrad param_grad) {
  check_channel_gradient(channel);
  dy = output_gradient(ctx, x, dy, param_grad == ParamGrad::accumulate);
  gradients(ctx, x, dy, param_grad == ParamGrad::accumulate, Tensor{});
  return channel_input_gradient(ctx, x.dims, dy, channel);
}

void Conv2d::check_channel_gradient(int channel) const {
  const Conv2dConfig& c = config_;
  STREHL_REQUIRE(channel >= 0 && channel < c.in_channels && c.stride == 1 && 2 * c.padding == c.kernel - 1, "conv '",
                 slab_.tensor(weight_).name, "': the gradient of input channel ", channel, " of ", c.in_channels,
                 " is for stride-1 'same' convolutions");
}

ConstTensor Conv2d::channel_input_gradient(const Context& ctx, Dims x, ConstTensor dz, int channel) {
  // dx_c = correlation of dz with w[:, c] rotated by 180 degrees: a tap convolution over the output channels.
  const Conv2dConfig& c = config_;
  const int K = c.out_channels, C = c.in_channels, k = c.kernel;
  Tensor flipped = channel_weight_.resize(ctx, {1, K, k, k});
  flipped_channel_weights(ctx, K, C, k, channel, slab_.value(weight_), flipped.data);
  const TapGeometry g{dz.dims.n, K, dz.dims.h, dz.dims.w, k, k - 1 - c.padding, c.channels_last};
  Tensor dx = channel_grad_.resize(ctx, {x.n, 1, x.h, x.w});
  tap_conv_forward(ctx, g, dz.data, flipped.data, nullptr, taps_.resize(ctx, {g.n, k * k, g.h, g.w}).data, dx.data);
  return dx;
}

void Conv2d::gradients(const Context& ctx, ConstTensor x, ConstTensor dy, bool params, Tensor dx) {
  const bool last = config_.channels_last;
  float* dw = params ? slab_.grad(weight_) : nullptr;
  if (uses_taps(ctx)) {
    const TapGeometry g = tap_geometry(x.dims);
    float* shifted = taps_.resize(ctx, {g.n, g.kernel * g.kernel, g.h, g.w}).data;
    // NHWC accumulates dw in one GEMM; NCHW sums per-sample partials
    float* partials = last ? nullptr : tap_partials_.resize(ctx, {g.n, g.kernel * g.kernel, 1, g.channels}).data;
    tap_conv_backward(ctx, g, x.data, slab_.value(weight_), dy.data, shifted, partials, dw, dx.data);
    return;
  }
  if (ctx.on_gpu() && !gemm_formulation()) {
    if (dw && uses_thin(ctx, x.dims)) {
      const ThinConvGeometry g = thin_geometry(x.dims);
      thin_conv_weight_gradient(ctx, g, x.data, dy.data, thin_partials_.resize(ctx, {1, 1, 1, int(g.partials_count())}).data, dw);
      if (!dx.data) return;
      dw = nullptr;  // dx below, by cuDNN
    }
    cudnn_.prepare(ctx, shape(x.dims));
    if (dw && last) {  // cuDNN's NHWC filter gradient is KRSC: into a buffer, then added to the slab's KCRS
      const Conv2dConfig& c = config_;
      Tensor g = weight_grad_krsc_.resize(ctx, {c.out_channels, c.kernel, c.kernel, c.in_channels});
      cudnn_.backward_filter(ctx, x.data, dy.data, g.data, 0.f);
      add_krsc_to_kcrs(ctx, c.out_channels, c.in_channels, c.kernel, c.kernel, g.data, dw);
    } else if (dw) {
      cudnn_.backward_filter(ctx, x.data, dy.data, dw, 1.f);
    }
    // The KRSC copy is made again: a small batch's forward (small_batch_gemm) does not make one, and
    // the copy is a few microseconds against the product's hundreds.
    if (dx.data) cudnn_.backward_data(ctx, cudnn_weight(ctx), dy.data, dx.data, 0.f);
    return;
  }
  if (!last) {
    gemm_backward(ctx, x, dy, dw, dx.data);
    return;
  }
  Tensor xc = cpu_input_.resize(ctx, x.dims), dyc = cpu_output_.resize(ctx, dy.dims);
  nhwc_to_nchw(ctx, x.dims, x.data, xc.data);
  nhwc_to_nchw(ctx, dy.dims, dy.data, dyc.data);
  Tensor dxc{};
  if (dx.data) dxc = cpu_input_grad_.resize(ctx, x.dims);
  gemm_backward(ctx, xc, dyc, dw, dxc.data);
  if (dx.data) nchw_to_nhwc(ctx, x.dims, dxc.data, dx.data);
}

}  // namespace strehl::nn
