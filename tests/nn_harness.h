// The consistency harness of the nn/ layers: every layer behind one small interface, run on a
// context with a deterministic slab and input; gradients against central finite differences on the
// CPU, and whole runs compared between the CPU and the GPU.
#pragma once
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "nn/parameter_slab.h"
#include "nn/tensor.h"
#include "tests/test_support.h"

namespace strehl::nn::testing {

// Finite-difference gradient tolerance (relative L2 over the checked components) for float layers.
constexpr double kFiniteDifference = 1e-2;
// CPU vs GPU layer parity (relative L2), as the issue asks: fp32, no TF32.
constexpr double kLayerParity = 1e-4;

struct LayerUnderTest {
  virtual ~LayerUnderTest() = default;
  virtual ConstTensor forward(const Context& ctx, ConstTensor x) = 0;
  virtual ConstTensor backward(const Context& ctx, ConstTensor x, ConstTensor dy) = 0;
};

// Adapts any layer with forward(ctx, x) and backward(ctx, x, dy).
template <class Layer>
struct Adapted : LayerUnderTest {
  template <class... Args>
  explicit Adapted(Args&&... args) : layer(std::forward<Args>(args)...) {}
  ConstTensor forward(const Context& ctx, ConstTensor x) override { return layer.forward(ctx, x); }
  ConstTensor backward(const Context& ctx, ConstTensor x, ConstTensor dy) override {
    return layer.backward(ctx, x, dy);
  }
  Layer layer;
};

using LayerFactory = std::function<std::unique_ptr<LayerUnderTest>(ParameterSlab&)>;

inline std::vector<float> random_values(int64_t n, uint32_t seed, float low = -1.f, float high = 1.f) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(low, high);
  std::vector<float> v(static_cast<size_t>(n));
  for (float& x : v) x = u(rng);
  return v;
}

// Values with |x| in [0.2, 1] and random sign: no kink of ReLU / LeakyReLU within a finite-difference step.
inline std::vector<float> values_away_from_zero(int64_t n, uint32_t seed) {
  auto v = random_values(n, seed, 0.2f, 1.f);
  std::mt19937 rng(seed + 1);
  for (float& x : v)
    if (rng() & 1) x = -x;
  return v;
}

// Everything one forward + backward produced, on the host.
struct LayerRun {
  std::vector<float> output, input_grad, parameter_grads, states, values;
};

inline LayerRun run_layer(const Context& ctx, const LayerFactory& factory, Dims x_dims, const std::vector<float>& x,
                          const std::vector<float>& dy, int forwards = 1) {
  ParameterSlab slab;
  auto layer = factory(slab);
  slab.allocate(ctx);
  slab.initialise(7);
  auto input = Buffer<float>::from_host(ctx, {x_dims.count()}, x);
  ConstTensor y{};
  for (int i = 0; i < forwards; ++i) y = layer->forward(ctx, {input.data(), x_dims});
  // An empty dy (a run made only to learn the output shape) back-propagates zeros.
  auto out_grad = dy.empty() ? Buffer<float>::zeros(ctx, {y.dims.count()}) : Buffer<float>::from_host(ctx, {y.dims.count()}, dy);
  ConstTensor dx = layer->backward(ctx, {input.data(), x_dims}, {out_grad.data(), y.dims});
  LayerRun run;
  run.output.resize(size_t(y.dims.count()));
  ctx.copy_to_host(run.output.data(), y.data, run.output.size() * sizeof(float));
  run.input_grad.resize(size_t(dx.dims.count()));
  ctx.copy_to_host(run.input_grad.data(), dx.data, run.input_grad.size() * sizeof(float));
  auto copy_field = [&](const float* p, int64_t n) {
    std::vector<float> h(static_cast<size_t>(n));
    ctx.copy_to_host(h.data(), p, h.size() * sizeof(float));
    return h;
  };
  if (slab.parameter_count()) {
    run.parameter_grads = copy_field(slab.grads(), slab.parameter_count());
    run.values = copy_field(slab.values(), slab.parameter_count());
  }
  if (slab.state_count()) run.states = copy_field(slab.states(), slab.state_count());
  return run;
}

// Central differences of `loss` with respect to p[i] at up to `points` evenly spread i, compared with
// `analytic`: the relative L2 error over those components.
inline double finite_difference_error(const std::function<double()>& loss, float* p, const float* analytic, int64_t n,
                                      float eps, int points = 120) {
  double num = 0, den = 0;
  const int64_t step = n > points ? n / points : 1;
  for (int64_t i = 0; i < n; i += step) {
    const float saved = p[i];
    p[i] = saved + eps;
    double up = loss();
    p[i] = saved - eps;
    double down = loss();
    p[i] = saved;
    double numeric = (up - down) / (2.0 * double(eps));
    num += (numeric - analytic[i]) * (numeric - analytic[i]);
    den += numeric * numeric;
  }
  return den > 0 ? std::sqrt(num / den) : std::sqrt(num);
}

struct GradientErrors {
  double input = 0;  // 0 where the layer makes no input gradient (a network's data input)
  double parameters = 0;  // worst tensor
  std::string worst;       // its name
};

// Backward of `factory`'s layer on the CPU against central differences of L = sum r . y. The step of a
// parameter tensor is eps times its RMS when that is below 1: a conv feeding a batch norm makes L
// invariant to the weights' scale, so the curvature, and the step that resolves it, scale with them.
inline GradientErrors check_gradients(const LayerFactory& factory, Dims x_dims, std::vector<float> x, float eps,
                                      uint32_t seed = 11, int points = 120) {
  auto ctx = strehl::testing::cpu_context();
  ParameterSlab slab;
  auto layer = factory(slab);
  slab.allocate(*ctx);
  slab.initialise(7);
  auto input = Buffer<float>::from_host(*ctx, {x_dims.count()}, x);
  ConstTensor x_view{input.data(), x_dims};
  ConstTensor y = layer->forward(*ctx, x_view);
  auto r = random_values(y.dims.count(), seed);
  auto dy = Buffer<float>::from_host(*ctx, {y.dims.count()}, r);
  ConstTensor dx = layer->backward(*ctx, x_view, {dy.data(), y.dims});
  std::vector<float> input_grad(dx.data, dx.data + dx.dims.count());
  std::vector<float> parameter_grads(slab.grads(), slab.grads() + slab.parameter_count());
  auto loss = [&] {
    ConstTensor out = layer->forward(*ctx, x_view);
    double l = 0;
    for (int64_t i = 0; i < out.dims.count(); ++i) l += double(r[i]) * out.data[i];
    return l;
  };
  GradientErrors e;
  if (dx.data) e.input = finite_difference_error(loss, input.data(), input_grad.data(), x_dims.count(), eps, points);
  for (const SlabTensor& t : slab.tensors()) {
    if (!t.trainable) continue;
    const float* v = slab.values() + t.offset;
    double squares = 0;
    for (int64_t i = 0; i < t.shape.count(); ++i) squares += double(v[i]) * v[i];
    const double rms = std::sqrt(squares / double(t.shape.count()));
    const float step = rms > 0 && rms < 1 ? float(eps * rms) : eps;
    double err = finite_difference_error(loss, slab.values() + t.offset, parameter_grads.data() + t.offset,
                                         t.shape.count(), step, points);
    if (std::getenv("STREHL_NN_VERBOSE")) std::printf("  %-28s %.2e\n", t.name.c_str(), err);
    if (err >= e.parameters) e.parameters = err, e.worst = t.name;
  }
  return e;
}

}  // namespace strehl::nn::testing
