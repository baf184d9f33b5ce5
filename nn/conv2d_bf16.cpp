// Conv2d on bfloat16 activations (conv2d.h: forward_bf16 and its backward), the SAC trunks' mixed
// precision. The GPU runs cuDNN's bf16 kernels on NHWC tensors; the CPU is its twin: the same
// rounded values through the fp32 GEMM formulation in NCHW, rounded to bf16 where cuDNN writes bf16.
#include "nn/channels_last.h"
#include "nn/conv2d.h"

namespace strehl::nn {

void Conv2d::check_bf16(Dims x) const {
  const Conv2dConfig& c = config_;
  STREHL_REQUIRE(c.channels_last && c.relu && bias_ >= 0 && !tap_shaped() && !c.bf16 && !c.gemm, "conv '",
                 slab_.tensor(weight_).name,
                 "': bf16 activations are for channels-last convolutions with bias and ReLU to several channels");
  STREHL_REQUIRE(x.c == c.in_channels || x.c == bf16_input_channels(), "conv '", slab_.tensor(weight_).name,
                 "' expects a bf16 input of ", c.in_channels, " channels, or stored with ", bf16_input_channels(),
                 ", got ", x.str());
  check_input({x.n, c.in_channels, x.h, x.w});
}

int Conv2d::bf16_input_channels() const { return bf16_stored_channels(config_.in_channels); }

Dims Conv2d::logical_input(Dims x) const { return {x.n, config_.in_channels, x.h, x.w}; }

ConstBf16Tensor Conv2d::cudnn_input_bf16(const Context& ctx, ConstBf16Tensor x) {
  const int padded = bf16_input_channels();
  if (padded == x.dims.c) return x;
  const Bf16Tensor p = input_padded_bf16_.resize(ctx, {x.dims.n, padded, x.dims.h, x.dims.w});
  copy_channels_bfloat16(ctx, x.dims.n * x.dims.plane(), x.dims.c, x.data, padded, p.data);
  return p;
}

const bfloat16_bits* Conv2d::bf16_weight(const Context& ctx) {
  const Conv2dConfig& c = config_;
  const int channels = bf16_input_channels();
  const int64_t count = int64_t(c.out_channels) * channels * c.kernel * c.kernel;
  if (weight_krsc_bf16_.empty()) weight_krsc_bf16_ = Buffer<bfloat16_bits>(ctx, {count});
  // Made again at every use: the fp32 weights change with every optimiser step (a few microseconds).
  kcrs_to_krsc_bfloat16(ctx, c.out_channels, c.in_channels, c.kernel, c.kernel, channels, slab_.value(weight_),
                        weight_krsc_bf16_.data());
  return weight_krsc_bf16_.data();
}

const float* Conv2d::rounded_weight(const Context& ctx) {
  const Conv2dConfig& c = config_;
  const Tensor w = weight_rounded_.resize(ctx, {c.out_channels, c.in_channels, c.kernel, c.kernel});
  copy_to_bfloat16(ctx, w.dims.count(), slab_.value(weight_), weight_bf16_);
  bfloat16_to_float(ctx, w.dims.count(), weight_bf16_.data(), w.data);
  return w.data;
}

Bf16Tensor Conv2d::convolve_bf16(const Context& ctx, ConstBf16Tensor x) {
  check_bf16(x.dims);
  const Bf16Tensor y = output_bf16_.resize(ctx, output_dims(x.dims));
  if (ctx.on_gpu()) {
    const ConstBf16Tensor xc = cudnn_input_bf16(ctx, x);
    ConvolutionShape s = shape(xc.dims);
    s.tf32 = false;
    s.bf16 = true;
    cudnn_.prepare(ctx, s);
    cudnn_.forward(ctx, xc.data, bf16_weight(ctx), y.data, 0.f);
    return y;
  }
  const Tensor xc = cpu_input_.resize(ctx, logical_input(x.dims));  // the real channels
  nhwc_bfloat16_to_nchw(ctx, xc.dims, x.dims.c, x.data, xc.data);
  const Tensor yc = cpu_output_.resize(ctx, y.dims), yl = bf16_staging_.resize(ctx, y.dims);
  gemm_forward(ctx, xc, yc.data, {}, rounded_weight(ctx));
  nchw_to_nhwc(ctx, y.dims, yc.data, yl.data);
  convert_to_bfloat16(ctx, y.dims.count(), yl.data, y.data);
  return y;
}

ConstBf16Tensor Conv2d::forward_bf16(const Context& ctx, ConstBf16Tensor x) {
  const Bf16Tensor y = convolve_bf16(ctx, x);
  add_channel_bias_relu_bfloat16(ctx, y, slab_.value(bias_));
  bf16_output_ = true;
  return y;
}

void Conv2d::forward_bf16(const Context& ctx, ConstBf16Tensor x, Tensor y) {
  STREHL_REQUIRE(y.dims == output_dims(x.dims), "conv '", slab_.tensor(weight_).name, "': fp32 output ",
                 y.dims.str(), " of a bf16 forward is not ", output_dims(x.dims).str());
  add_channel_bias_relu_bfloat16_to_float(ctx, convolve_bf16(ctx, x), slab_.value(bias_), y);
  bf16_output_ = false;  // output_bf16_ holds the convolution before the bias
}

void Conv2d::bf16_gradients(const Context& ctx, ConstBf16Tensor x, ConstBf16Tensor dz, bool params, Bf16Tensor dx) {
  const Conv2dConfig& c = config_;
  const int K = c.out_channels, C = c.in_channels, k = c.kernel;
  const int64_t weights = int64_t(K) * C * k * k;
  const int krsc_c = bf16_input_channels();  // the KRSC weight gradient: cuDNN's padded layout, on both backends
  if (weight_grad_krsc_bf16_.empty()) weight_grad_krsc_bf16_ = Buffer<bfloat16_bits>(ctx, {int64_t(K) * krsc_c * k * k});
  bfloat16_bits* dw_krsc = weight_grad_krsc_bf16_.data();
  if (ctx.on_gpu()) {
    const ConstBf16Tensor xc = cudnn_input_bf16(ctx, x);  // x, or padded again (a few microseconds)
    ConvolutionShape s = shape(xc.dims);
    s.tf32 = false;
    s.bf16 = true;
    cudnn_.prepare(ctx, s);
    if (params) cudnn_.backward_filter(ctx, xc.data, dz.data, dw_krsc, 0.f);
    if (dx.data && xc.data == x.data) {  // dx in x's layout
      cudnn_.backward_data(ctx, bf16_weight(ctx), dz.data, dx.data, 0.f);
    } else if (dx.data) {  // into the padded layout, then the real channels out of it
      const Bf16Tensor dxc = input_grad_padded_bf16_.resize(ctx, xc.dims);
      cudnn_.backward_data(ctx, bf16_weight(ctx), dz.data, dxc.data, 0.f);
      copy_channels_bfloat16(ctx, x.dims.n * x.dims.plane(), krsc_c, dxc.data, C, dx.data);
    }
  } else {
    const Tensor xc = cpu_input_.resize(ctx, logical_input(x.dims)), zc = cpu_output_.resize(ctx, dz.dims);
    nhwc_bfloat16_to_nchw(ctx, xc.dims, x.dims.c, x.data, xc.data);
    nhwc_bfloat16_to_nchw(ctx, zc.dims, zc.dims.c, dz.data, zc.data);
    Tensor dw{}, dxc{};
    if (params) {
      dw = weight_grad_staging_.resize(ctx, {K, C, k, k});
      ctx.fill_zero(dw.data, sizeof(float) * weights);
    }
    if (dx.data) dxc = cpu_input_grad_.resize(ctx, logical_input(x.dims));
    gemm_backward(ctx, xc, zc, dw.data, dxc.data, rounded_weight(ctx));
    // cuDNN writes the weight gradient and dx in bf16: round them here too
    if (params) kcrs_to_krsc_bfloat16(ctx, K, C, k, k, krsc_c, dw.data, dw_krsc);
    if (dx.data) nchw_to_nhwc_bfloat16(ctx, dxc.dims, dxc.data, x.dims.c, dx.data);  // in x's layout
  }
  if (params) add_krsc_bfloat16_to_kcrs(ctx, K, C, k, k, krsc_c, dw_krsc, slab_.grad(weight_));
}

Bf16Tensor Conv2d::bf16_output_gradient(const Context& ctx, ConstBf16Tensor x, ConstBf16Tensor dy, bool params) {
  check_bf16(x.dims);
  STREHL_REQUIRE(bf16_output_ && output_bf16_.dims() == dy.dims && dy.dims == output_dims(x.dims), "conv '",
                 slab_.tensor(weight_).name, "': bf16 backward of ", dy.dims.str(),
                 " without a bf16-output forward of that shape");
  const Bf16Tensor dz = relu_grad_bf16_.resize(ctx, dy.dims);
  relu_gradient_bfloat16(ctx, output_bf16_.view(), dy, dz, params ? slab_.grad(bias_) : nullptr);
  return dz;
}

Bf16Tensor Conv2d::bf16_output_gradient(const Context& ctx, ConstBf16Tensor x, ConstTensor y, ConstTensor dy,
                                        bool params) {
  check_bf16(x.dims);
  STREHL_REQUIRE(!bf16_output_ && y.dims == dy.dims && dy.dims == output_dims(x.dims), "conv '",
                 slab_.tensor(weight_).name, "': fp32-output bf16 backward of ", dy.dims.str(),
                 " without an fp32-output forward of that shape");
  const Bf16Tensor dz = relu_grad_bf16_.resize(ctx, dy.dims);
  relu_gradient_float_to_bfloat16(ctx, y, dy, dz, params ? slab_.grad(bias_) : nullptr);
  return dz;
}

ConstBf16Tensor Conv2d::bf16_backward_from(const Context& ctx, ConstBf16Tensor x, ConstBf16Tensor dz,
                                           InputGrad input_grad, bool params) {
  Bf16Tensor dx{};
  if (input_grad == InputGrad::compute) dx = input_grad_bf16_.resize(ctx, x.dims);
  bf16_gradients(ctx, x, dz, params, dx);
  return dx;
}

ConstTensor Conv2d::bf16_channel_gradient_from(const Context& ctx, ConstBf16Tensor x, ConstBf16Tensor dz, int channel,
                                               bool params) {
  bf16_gradients(ctx, x, dz, params, Bf16Tensor{});
  // dz behind the ReLU in fp32 for the tap convolution (a 64 -> 1 pass, as input_channel_backward's)
  const Tensor z = bf16_staging_.resize(ctx, dz.dims);
  bfloat16_to_float(ctx, dz.dims.count(), dz.data, z.data);
  return channel_input_gradient(ctx, x.dims, z, channel);
}

ConstBf16Tensor Conv2d::backward_bf16(const Context& ctx, ConstBf16Tensor x, ConstBf16Tensor dy, InputGrad input_grad,
                                     ParamGrad param_grad) {
  const bool params = param_grad == ParamGrad::accumulate;
  return bf16_backward_from(ctx, x, bf16_output_gradient(ctx, x, dy, params), input_grad, params);
}

ConstBf16Tensor Conv2d::backward_bf16(const Context& ctx, ConstBf16Tensor x, ConstTensor y, ConstTensor dy,
                                     InputGrad input_grad, ParamGrad param_grad) {
  const bool params = param_grad == ParamGrad::accumulate;
  return bf16_backward_from(ctx, x, bf16_output_gradient(ctx, x, y, dy, params), input_grad, params);
}

ConstTensor Conv2d::input_channel_backward_bf16(const Context& ctx, ConstBf16Tensor x, ConstBf16Tensor dy, int channel,
                                                ParamGrad param_grad) {
  check_channel_gradient(channel);
  const bool params = param_grad == ParamGrad::accumulate;
  return bf16_channel_gradient_from(ctx, x, bf16_output_gradient(ctx, x, dy, params), channel, params);
}

ConstTensor Conv2d::input_channel_backward_bf16(const Context& ctx, ConstBf16Tensor x, ConstTensor y, ConstTensor dy,
                                                int channel, ParamGrad param_grad) {
  check_channel_gradient(channel);
  const bool params = param_grad == ParamGrad::accumulate;
  return bf16_channel_gradient_from(ctx, x, bf16_output_gradient(ctx, x, y, dy, params), channel, params);
}

}  // namespace strehl::nn
