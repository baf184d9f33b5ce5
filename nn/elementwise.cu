#include "nn/elementwise.h"

#include <cmath>

#include "kernels/float4_access.h"
#include "kernels/launch.h"

namespace strehl::nn {
namespace {

void activation_forward(const Context& ctx, ActivationKind kind, float slope, int64_t n, const float* x, float* y) {
  switch (kind) {
    case ActivationKind::relu:
      for_each(ctx, n, [=] STREHL_HD(int64_t i) { y[i] = x[i] > 0.f ? x[i] : 0.f; });
      break;
    case ActivationKind::leaky_relu:
      for_each(ctx, n, [=] STREHL_HD(int64_t i) { y[i] = x[i] > 0.f ? x[i] : slope * x[i]; });
      break;
    case ActivationKind::tanh:
      for_each(ctx, n, [=] STREHL_HD(int64_t i) { y[i] = tanhf(x[i]); });
      break;
  }
}

void activation_backward(const Context& ctx, ActivationKind kind, float slope, int64_t n, const float* x,
                         const float* y, const float* dy, float* dx) {
  const bool piecewise = kind == ActivationKind::relu || kind == ActivationKind::leaky_relu;
  if (piecewise && quad_aligned(n, x, dy, dx)) {
    const bool leaky = kind == ActivationKind::leaky_relu;
    for_each(ctx, n / 4, [=] STREHL_HD(int64_t q) {
      const Float4 a = load4(x + 4 * q), g = load4(dy + 4 * q);
      Float4 r;
      for (int k = 0; k < 4; ++k) r.v[k] = a.v[k] > 0.f ? g.v[k] : (leaky ? slope * g.v[k] : 0.f);
      store4(dx + 4 * q, r);
    });
    return;
  }
  switch (kind) {
    case ActivationKind::relu:
      for_each(ctx, n, [=] STREHL_HD(int64_t i) { dx[i] = x[i] > 0.f ? dy[i] : 0.f; });
      break;
    case ActivationKind::leaky_relu:
      for_each(ctx, n, [=] STREHL_HD(int64_t i) { dx[i] = x[i] > 0.f ? dy[i] : slope * dy[i]; });
      break;
    case ActivationKind::tanh:
      for_each(ctx, n, [=] STREHL_HD(int64_t i) { dx[i] = dy[i] * (1.f - y[i] * y[i]); });
      break;
  }
}

}  // namespace

ConstTensor ElementwiseActivation::forward(const Context& ctx, ConstTensor x) {
  Tensor y = output_.resize(ctx, x.dims);
  activation_forward(ctx, kind_, slope_, x.dims.count(), x.data, y.data);
  return y;
}

ConstTensor ElementwiseActivation::backward(const Context& ctx, ConstTensor x, ConstTensor dy) {
  STREHL_REQUIRE(dy.dims == x.dims, "activation: output gradient ", dy.dims.str(), " does not match the input ",
                 x.dims.str());
  STREHL_REQUIRE(kind_ != ActivationKind::tanh || output_.dims() == x.dims,
                 "tanh: backward without a forward of the same shape ", x.dims.str());
  Tensor dx = input_grad_.resize(ctx, x.dims);
  activation_backward(ctx, kind_, slope_, x.dims.count(), x.data, output_.view().data, dy.data, dx.data);
  return dx;
}

}  // namespace strehl::nn

namespace strehl::nn {

void relu_gradient_from_output(const Context& ctx, ConstTensor y, ConstTensor dy, Tensor dx) {
  STREHL_REQUIRE(y.dims == dy.dims && y.dims == dx.dims, "ReLU backward: shapes ", y.dims.str(), ", ", dy.dims.str(),
                 " and ", dx.dims.str(), " differ");
  // relu(x) > 0 exactly where x > 0, so ReLU's own backward takes the output in place of the input.
  activation_backward(ctx, ActivationKind::relu, 0.f, y.dims.count(), y.data, y.data, dy.data, dx.data);
}

void add_tensors(const Context& ctx, ConstTensor a, ConstTensor b, Tensor out) {
  STREHL_REQUIRE(a.dims == b.dims && a.dims == out.dims, "add: shapes ", a.dims.str(), ", ", b.dims.str(), " and ",
                 out.dims.str(), " differ");
  const float* pa = a.data;
  const float* pb = b.data;
  float* po = out.data;
  if (quad_aligned(a.dims.count(), pa, pb, po)) {
    for_each(ctx, a.dims.count() / 4, [=] STREHL_HD(int64_t q) {
      const Float4 x = load4(pa + 4 * q), y = load4(pb + 4 * q);
      Float4 r;
      for (int k = 0; k < 4; ++k) r.v[k] = x.v[k] + y.v[k];
      store4(po + 4 * q, r);
    });
    return;
  }
  for_each(ctx, a.dims.count(), [=] STREHL_HD(int64_t i) { po[i] = pa[i] + pb[i]; });
}

}  // namespace strehl::nn
