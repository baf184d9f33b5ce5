#include "nn/conv2d.h"

#include "engine/core/gemm.h"
#include "nn/channel_bias.h"
#include "nn/elementwise.h"
#include "nn/im2col.h"

namespace strehl::nn {

Conv2d::Conv2d(ParameterSlab& slab, const std::string& name, const Conv2dConfig& config)
    : slab_(slab), config_(config) {
  const Conv2dConfig& c = config;
  STREHL_REQUIRE(c.in_channels > 0 && c.out_channels > 0 && c.kernel > 0 && c.stride > 0 && c.padding >= 0,
                 "conv '", name, "': channels, kernel and stride must be > 0 and padding >= 0 (got in ", c.in_channels,
                 ", out ", c.out_channels, ", kernel ", c.kernel, ", stride ", c.stride, ", padding ", c.padding, ")");
  weight_ = slab.add_parameter(name + ".weight", {c.out_channels, c.in_channels, c.kernel, c.kernel}, c.weight_init);
  if (c.bias) bias_ = slab.add_parameter(name + ".bias", {c.out_channels}, c.bias_init);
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
          false, config_.measured};
}

Dims Conv2d::output_dims(Dims input) const { return shape(input).output(); }

ConstTensor Conv2d::forward(const Context& ctx, ConstTensor x) {
  check_input(x.dims);
  Tensor y = output_.resize(ctx, output_dims(x.dims));
  const float* w = slab_.value(weight_);
  if (uses_taps(ctx)) {
    const TapGeometry g = tap_geometry(x.dims);
    tap_conv_forward(ctx, g, x.data, w, nullptr, taps_.resize(ctx, {g.n, g.kernel * g.kernel, g.h, g.w}).data, y.data);
  } else if (ctx.on_gpu()) {
    cudnn_.prepare(ctx, shape(x.dims));
    cudnn_.forward(ctx, x.data, w, y.data, 0.f);
  } else {
    const ConvGeometry g{x.dims.n, x.dims.c, x.dims.h, x.dims.w, config_.kernel, config_.kernel, config_.stride,
                         config_.padding};
    const int64_t rows = g.rows(), cols = g.columns();
    float* columns = static_cast<float*>(ctx.scratch(sizeof(float) * (rows + config_.out_channels) * cols));
    float* result = columns + rows * cols;  // (out, n, oh, ow)
    im2col(ctx, g, x.data, columns);
    // Row-major result (out x cols) = w (out x rows) * columns (rows x cols), written column-major.
    gemm(ctx, Transpose::no, Transpose::no, int(cols), config_.out_channels, int(rows), 1.f, columns, int(cols), w,
         int(rows), 0.f, result, int(cols));
    cnhw_to_nchw(ctx, y.dims.n, y.dims.c, y.dims.plane(), result, y.data);
  }
  const float* bias = bias_ >= 0 ? slab_.value(bias_) : nullptr;
  if (config_.relu)
    add_channel_bias_relu(ctx, y, bias);
  else if (bias)
    add_channel_bias(ctx, y, bias);
  return y;
}

ConstTensor Conv2d::backward(const Context& ctx, ConstTensor x, ConstTensor dy, InputGrad input_grad,
                             ParamGrad param_grad) {
  check_input(x.dims);
  STREHL_REQUIRE(dy.dims == output_dims(x.dims), "conv '", slab_.tensor(weight_).name, "': output gradient ",
                 dy.dims.str(), " does not match the output ", output_dims(x.dims).str());
  if (config_.relu) {  // through the fused ReLU first, masked by the last forward's output
    STREHL_REQUIRE(output_.dims() == dy.dims, "conv '", slab_.tensor(weight_).name,
                   "': backward without a forward of the same shape ", dy.dims.str());
    Tensor dz = relu_grad_.resize(ctx, dy.dims);
    relu_gradient_from_output(ctx, output_.view(), dy, dz);
    dy = dz;
  }
  const float* w = slab_.value(weight_);
  float* dw = slab_.grad(weight_);
  const bool params = param_grad == ParamGrad::accumulate;
  if (bias_ >= 0 && params) accumulate_channel_sums(ctx, dy, slab_.grad(bias_));
  Tensor dx{};
  if (input_grad == InputGrad::compute) dx = input_grad_.resize(ctx, x.dims);
  if (uses_taps(ctx)) {
    const TapGeometry g = tap_geometry(x.dims);
    float* shifted = taps_.resize(ctx, {g.n, g.kernel * g.kernel, g.h, g.w}).data;
    float* partials = tap_partials_.resize(ctx, {g.n, g.kernel * g.kernel, 1, g.channels}).data;
    tap_conv_backward(ctx, g, x.data, w, dy.data, shifted, partials, params ? dw : nullptr, dx.data);
    return dx;
  }
  if (ctx.on_gpu()) {
    cudnn_.prepare(ctx, shape(x.dims));
    if (params) cudnn_.backward_filter(ctx, x.data, dy.data, dw, 1.f);
    if (dx.data) cudnn_.backward_data(ctx, w, dy.data, dx.data, 0.f);
    return dx;
  }
  const ConvGeometry g{x.dims.n, x.dims.c, x.dims.h, x.dims.w, config_.kernel, config_.kernel, config_.stride,
                       config_.padding};
  const int64_t rows = g.rows(), cols = g.columns();
  const int out = config_.out_channels;
  float* columns = static_cast<float*>(ctx.scratch(sizeof(float) * (rows + out) * cols));
  float* dy_cnhw = columns + rows * cols;
  nchw_to_cnhw(ctx, dy.dims.n, out, dy.dims.plane(), dy.data, dy_cnhw);
  if (params) {
    im2col(ctx, g, x.data, columns);
    // dw (out x rows) += dy (out x cols) * columns^T
    gemm(ctx, Transpose::yes, Transpose::no, int(rows), out, int(cols), 1.f, columns, int(cols), dy_cnhw, int(cols),
         1.f, dw, int(rows));
  }
  if (!dx.data) return dx;
  // d columns (rows x cols) = w^T (rows x out) * dy (out x cols), into the columns' space
  gemm(ctx, Transpose::no, Transpose::yes, int(cols), int(rows), out, 1.f, dy_cnhw, int(cols), w, int(rows), 0.f,
       columns, int(cols));
  col2im(ctx, g, columns, dx.data);
  return dx;
}

}  // namespace strehl::nn
