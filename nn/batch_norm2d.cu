#include "nn/batch_norm2d.h"

#include <cmath>

#include "kernels/launch.h"
#include "nn/channel_bias.h"
#include "nn/cudnn_support.h"

namespace strehl::nn {
namespace {

// Batch statistics in double, one channel per thread: M values per channel, read twice.
void cpu_train_forward(Dims d, const float* x, const float* gamma, const float* beta, float* running_mean,
                       float* running_var, float* saved_mean, float* saved_inv_std, float* y) {
  const int64_t plane = d.plane();
  const double m = double(d.n) * plane;
#pragma omp parallel for schedule(static) if (d.c > 1)
  for (int c = 0; c < d.c; ++c) {
    double sum = 0, squares = 0;
    for (int n = 0; n < d.n; ++n) {
      const float* p = x + (int64_t(n) * d.c + c) * plane;
      for (int64_t i = 0; i < plane; ++i) sum += p[i];
    }
    const double mean = sum / m;
    for (int n = 0; n < d.n; ++n) {
      const float* p = x + (int64_t(n) * d.c + c) * plane;
      for (int64_t i = 0; i < plane; ++i) squares += (p[i] - mean) * (p[i] - mean);
    }
    const double var = squares / m;
    const double inv_std = 1.0 / std::sqrt(var + BatchNorm2d::kEpsilon);
    saved_mean[c] = float(mean);
    saved_inv_std[c] = float(inv_std);
    running_mean[c] = float((1 - BatchNorm2d::kMomentum) * running_mean[c] + BatchNorm2d::kMomentum * mean);
    running_var[c] = float((1 - BatchNorm2d::kMomentum) * running_var[c] + BatchNorm2d::kMomentum * var * m / (m - 1));
    const double scale = gamma[c] * inv_std, shift = beta[c] - mean * scale;
    for (int n = 0; n < d.n; ++n) {
      const int64_t base = (int64_t(n) * d.c + c) * plane;
      for (int64_t i = 0; i < plane; ++i) y[base + i] = float(x[base + i] * scale + shift);
    }
  }
}

void cpu_train_backward(Dims d, const float* x, const float* dy, const float* gamma, const float* saved_mean,
                        const float* saved_inv_std, float* dgamma, float* dbeta, float* dx) {
  const int64_t plane = d.plane();
  const double m = double(d.n) * plane;
#pragma omp parallel for schedule(static) if (d.c > 1)
  for (int c = 0; c < d.c; ++c) {
    const double mean = saved_mean[c], inv_std = saved_inv_std[c];
    double sum_dy = 0, sum_dy_xhat = 0;
    for (int n = 0; n < d.n; ++n) {
      const int64_t base = (int64_t(n) * d.c + c) * plane;
      for (int64_t i = 0; i < plane; ++i) {
        sum_dy += dy[base + i];
        sum_dy_xhat += dy[base + i] * (x[base + i] - mean) * inv_std;
      }
    }
    dgamma[c] += float(sum_dy_xhat);
    dbeta[c] += float(sum_dy);
    if (!dx) continue;
    const double scale = gamma[c] * inv_std / m;
    for (int n = 0; n < d.n; ++n) {
      const int64_t base = (int64_t(n) * d.c + c) * plane;
      for (int64_t i = 0; i < plane; ++i) {
        double xhat = (x[base + i] - mean) * inv_std;
        dx[base + i] = float(scale * (m * dy[base + i] - sum_dy - xhat * sum_dy_xhat));
      }
    }
  }
}

void eval_forward(const Context& ctx, Dims d, const float* x, const float* gamma, const float* beta,
                  const float* running_mean, const float* running_var, float* y) {
  const int channels = d.c;
  const int64_t plane = d.plane();
  const float eps = float(BatchNorm2d::kEpsilon);
  for_each(ctx, d.count(), [=] STREHL_HD(int64_t i) {
    int c = int(i / plane % channels);
    // one explicit fused multiply-add: nvcc would contract `* gamma + beta` and the host compiler not
    // (the same bits on both, as ChannelTransform's)
    y[i] = fmaf((x[i] - running_mean[c]) / sqrtf(running_var[c] + eps), gamma[c], beta[c]);
  });
}

// dx = gamma dy / std; dy * xhat into `product` for the dgamma reduction.
void eval_backward_elements(const Context& ctx, Dims d, const float* x, const float* dy, const float* gamma,
                            const float* running_mean, const float* running_var, float* product, float* dx) {
  const int channels = d.c;
  const int64_t plane = d.plane();
  const float eps = float(BatchNorm2d::kEpsilon);
  for_each(ctx, d.count(), [=] STREHL_HD(int64_t i) {
    int c = int(i / plane % channels);
    float inv_std = 1.f / sqrtf(running_var[c] + eps);
    product[i] = dy[i] * (x[i] - running_mean[c]) * inv_std;
    if (dx) dx[i] = dy[i] * gamma[c] * inv_std;
  });
}

#ifdef STREHL_WITH_CUDNN
constexpr cudnnBatchNormMode_t kMode = CUDNN_BATCHNORM_SPATIAL;

struct BnDescriptors {
  TensorDescriptor x, parameters;
  explicit BnDescriptors(Dims d) : x(d) {
    STREHL_CUDNN_CHECK(cudnnDeriveBNTensorDescriptor(parameters.get(), x.get(), kMode));
  }
};
#endif

}  // namespace

BatchNorm2d::BatchNorm2d(ParameterSlab& slab, const std::string& name, int channels, Initialiser weight_init)
    : slab_(slab), channels_(channels) {
  STREHL_REQUIRE(channels > 0, "batch norm '", name, "' needs channels > 0, got ", channels);
  weight_ = slab.add_parameter(name + ".weight", {channels}, weight_init);
  bias_ = slab.add_parameter(name + ".bias", {channels}, Initialiser::zeros());
  running_mean_ = slab.add_state(name + ".running_mean", {channels}, Initialiser::zeros());
  running_var_ = slab.add_state(name + ".running_var", {channels}, Initialiser::constant(1.f));
}

void BatchNorm2d::check(Dims x) const {
  const std::string& name = slab_.tensor(weight_).name;
  STREHL_REQUIRE(x.c == channels_, "batch norm '", name, "' expects ", channels_, " channels, got ", x.str());
  STREHL_REQUIRE(!training_ || int64_t(x.n) * x.plane() > 1, "batch norm '", name,
                 "' in training needs more than one value per channel, got ", x.str());
}

ChannelTransform BatchNorm2d::eval_transform() const {
  STREHL_REQUIRE(!training_, "batch norm '", slab_.tensor(weight_).name, "': an eval transform in training mode");
  ChannelTransform t;
  t.mean = slab_.value(running_mean_), t.var = slab_.value(running_var_);
  t.gamma = slab_.value(weight_), t.beta = slab_.value(bias_);
  t.eps = float(kEpsilon);
  return t;
}

ConstTensor BatchNorm2d::forward(const Context& ctx, ConstTensor x) {
  check(x.dims);
  Tensor y = output_.resize(ctx, x.dims);
  const float* gamma = slab_.value(weight_);
  const float* beta = slab_.value(bias_);
  float* running_mean = slab_.value(running_mean_);
  float* running_var = slab_.value(running_var_);
  if (!training_) {
    eval_forward(ctx, x.dims, x.data, gamma, beta, running_mean, running_var, y.data);
    return y;
  }
  if (saved_mean_.empty()) {
    saved_mean_ = Buffer<float>(ctx, {channels_});
    saved_inv_std_ = Buffer<float>(ctx, {channels_});
  }
  if (ctx.on_gpu()) {
#ifdef STREHL_WITH_CUDNN
    BnDescriptors desc(x.dims);
    const float one = 1.f, zero = 0.f;
    STREHL_CUDNN_CHECK(cudnnBatchNormalizationForwardTraining(
        cudnn(ctx), kMode, &one, &zero, desc.x.get(), x.data, desc.x.get(), y.data, desc.parameters.get(), gamma, beta,
        kMomentum, running_mean, running_var, kEpsilon, saved_mean_.data(), saved_inv_std_.data()));
#else
    ctx.cudnn_handle();
#endif
    return y;
  }
  cpu_train_forward(x.dims, x.data, gamma, beta, running_mean, running_var, saved_mean_.data(),
                    saved_inv_std_.data(), y.data);
  return y;
}

ConstTensor BatchNorm2d::backward(const Context& ctx, ConstTensor x, ConstTensor dy, InputGrad input_grad) {
  check(x.dims);
  STREHL_REQUIRE(dy.dims == x.dims, "batch norm '", slab_.tensor(weight_).name, "': output gradient ", dy.dims.str(),
                 " does not match the input ", x.dims.str());
  const float* gamma = slab_.value(weight_);
  float* dgamma = slab_.grad(weight_);
  float* dbeta = slab_.grad(bias_);
  Tensor dx{};
  if (input_grad == InputGrad::compute) dx = input_grad_.resize(ctx, x.dims);
  if (!training_) {
    Tensor product = scratch_.resize(ctx, x.dims);
    eval_backward_elements(ctx, x.dims, x.data, dy.data, gamma, slab_.value(running_mean_),
                           slab_.value(running_var_), product.data, dx.data);
    accumulate_channel_sums(ctx, product, dgamma);
    accumulate_channel_sums(ctx, dy, dbeta);
    return dx;
  }
  STREHL_REQUIRE(!saved_mean_.empty(), "batch norm '", slab_.tensor(weight_).name,
                 "': backward in training mode before any training forward");
  if (ctx.on_gpu()) {
#ifdef STREHL_WITH_CUDNN
    BnDescriptors desc(x.dims);
    float* dx_out = dx.data ? dx.data : scratch_.resize(ctx, x.dims).data;  // cuDNN always writes dx
    const float one = 1.f, zero = 0.f;
    STREHL_CUDNN_CHECK(cudnnBatchNormalizationBackward(cudnn(ctx), kMode, &one, &zero, &one, &one, desc.x.get(),
                                                       x.data, desc.x.get(), dy.data, desc.x.get(), dx_out,
                                                       desc.parameters.get(), gamma, dgamma, dbeta, kEpsilon,
                                                       saved_mean_.data(), saved_inv_std_.data()));
#else
    ctx.cudnn_handle();
#endif
    return dx;
  }
  cpu_train_backward(x.dims, x.data, dy.data, gamma, saved_mean_.data(), saved_inv_std_.data(), dgamma, dbeta,
                     dx.data);
  return dx;
}

}  // namespace strehl::nn
