#include "nn/parameter_slab.h"

#include <cmath>

#include "kernels/launch.h"
#include "kernels/random.h"

namespace strehl::nn {
namespace {

constexpr uint32_t kInitialiserStream = uint32_t(RandomStream::nn_initialiser);
// Tensors start on 64-byte boundaries: vector loads in cuDNN kernels, no false sharing on the CPU.
constexpr int64_t kAlignFloats = 16;
// State tensors draw from a disjoint index range of the same stream.
constexpr uint64_t kStateIndexBase = uint64_t(1) << 40;

int64_t aligned(int64_t n) { return (n + kAlignFloats - 1) / kAlignFloats * kAlignFloats; }

void fill_tensor(const Context& ctx, float* out, int64_t n, Initialiser init, double xavier_bound, uint32_t seed,
                 uint64_t first_index) {
  const float a = init.a, b = init.b;
  const float bound = float(xavier_bound);
  const RandomKey key{seed, kInitialiserStream};
  switch (init.kind) {
    case Initialiser::Kind::zeros:
      for_each(ctx, n, [=] STREHL_HD(int64_t i) { out[i] = 0.f; });
      break;
    case Initialiser::Kind::constant:
      for_each(ctx, n, [=] STREHL_HD(int64_t i) { out[i] = a; });
      break;
    case Initialiser::Kind::normal:
      for_each(ctx, n, [=] STREHL_HD(int64_t i) { out[i] = a + b * float(standard_normal(key, first_index + i)); });
      break;
    case Initialiser::Kind::xavier_uniform:
      for_each(ctx, n, [=] STREHL_HD(int64_t i) {
        double u = uniform_open(philox_words(key, first_index + i, 0).v[0]);
        out[i] = float((2.0 * u - 1.0) * bound);
      });
      break;
  }
}

// PyTorch's torch.optim.Adam (foreach=False): the moments, then p -= lr/bc1 * m / (sqrt(v)/sqrt(bc2) + eps).
// Scalars rounded to float from double (in float, 1 - 0.999f is 1.3e-5 off 0.001).
struct AdamScalars {
  float beta1, beta2, one_minus_beta1, one_minus_beta2, epsilon, weight_decay, step_size, bias_correction2_sqrt;
};
constexpr int kAdamScalarFloats = int(sizeof(AdamScalars) / sizeof(float));

// Step t's scalars, the same code on the host and on the device.
STREHL_HD inline AdamScalars adam_scalars(const AdamConfig& config, int64_t t) {
  const double beta1 = config.beta1, beta2 = config.beta2;
  const double bias_correction1 = 1.0 - ::pow(beta1, double(t));
  const double bias_correction2 = 1.0 - ::pow(beta2, double(t));
  return {float(beta1), float(beta2), float(1.0 - beta1), float(1.0 - beta2), float(config.epsilon),
          float(config.weight_decay), float(config.learning_rate / bias_correction1), float(::sqrt(bias_correction2))};
}

STREHL_HD inline void adam_element(int64_t i, float* value, const float* grad, float* m, float* v, const AdamScalars& c) {
  float g = grad[i] + c.weight_decay * value[i];
  float mi = c.beta1 * m[i] + c.one_minus_beta1 * g;
  float vi = c.beta2 * v[i] + c.one_minus_beta2 * g * g;
  m[i] = mi;
  v[i] = vi;
  value[i] -= c.step_size * mi / (sqrtf(vi) / c.bias_correction2_sqrt + c.epsilon);
}

void adam_update(const Context& ctx, int64_t n, float* value, const float* grad, float* m, float* v, AdamScalars c) {
  for_each(ctx, n, [=] STREHL_HD(int64_t i) { adam_element(i, value, grad, m, v, c); });
}

// The same with the scalars read from device memory (written by the step's first kernel).
void adam_update(const Context& ctx, int64_t n, float* value, const float* grad, float* m, float* v,
                 const AdamScalars* scalars) {
  for_each(ctx, n, [=] STREHL_HD(int64_t i) { adam_element(i, value, grad, m, v, *scalars); });
}

}  // namespace

int ParameterSlab::add(const std::string& name, Shape shape, Initialiser init, bool trainable) {
  STREHL_REQUIRE(!allocated(), "tensor '", name, "' registered after the parameter slab was allocated");
  STREHL_REQUIRE(find(name) < 0, "tensor name '", name, "' registered twice");
  STREHL_REQUIRE(shape.count() > 0, "tensor '", name, "' has an empty shape ", shape.str());
  int64_t& count = trainable ? parameter_count_ : state_count_;
  tensors_.push_back({name, std::move(shape), init, trainable, count});
  count = aligned(count + tensors_.back().shape.count());
  return int(tensors_.size()) - 1;
}

int ParameterSlab::add_parameter(const std::string& name, Shape shape, Initialiser init) {
  return add(name, std::move(shape), init, true);
}

int ParameterSlab::add_state(const std::string& name, Shape shape, Initialiser init) {
  return add(name, std::move(shape), init, false);
}

int ParameterSlab::find(const std::string& name) const {
  for (size_t i = 0; i < tensors_.size(); ++i)
    if (tensors_[i].name == name) return int(i);
  return -1;
}

void ParameterSlab::allocate(const Context& ctx) {
  STREHL_REQUIRE(!allocated(), "the parameter slab is allocated already");
  storage_ = Buffer<float>::zeros(ctx, {4 * parameter_count_ + state_count_ + 1});
  device_step_ = Buffer<int64_t>::zeros(ctx, {1});
  device_scalars_ = Buffer<float>::zeros(ctx, {kAdamScalarFloats});
}

float* ParameterSlab::field(int index) {
  STREHL_REQUIRE(allocated(), "the parameter slab is used before allocate()");
  return storage_.data() + index * parameter_count_;
}

float* ParameterSlab::value(int id) {
  const SlabTensor& t = tensors_.at(id);
  return (t.trainable ? values() : states()) + t.offset;
}

float* ParameterSlab::grad(int id) {
  const SlabTensor& t = tensors_.at(id);
  STREHL_REQUIRE(t.trainable, "tensor '", t.name, "' is state and has no gradient");
  return grads() + t.offset;
}

void ParameterSlab::initialise(uint32_t seed) {
  for (size_t id = 0; id < tensors_.size(); ++id) {
    const SlabTensor& t = tensors_[id];
    double bound = 0;
    if (t.init.kind == Initialiser::Kind::xavier_uniform) {
      STREHL_REQUIRE(t.shape.rank() >= 2, "xavier-uniform needs a tensor of rank >= 2, '", t.name, "' is ",
                     t.shape.str());
      int64_t receptive = t.shape.count() / (t.shape[0] * t.shape[1]);
      double fan_in = double(t.shape[1] * receptive), fan_out = double(t.shape[0] * receptive);
      bound = t.init.a * std::sqrt(6.0 / (fan_in + fan_out));
    }
    uint64_t first = (t.trainable ? 0 : kStateIndexBase) + uint64_t(t.offset);
    fill_tensor(context(), value(int(id)), t.shape.count(), t.init, bound, seed, first);
  }
}

void ParameterSlab::zero_grad() { context().fill_zero(grads(), std::size_t(parameter_count_) * sizeof(float)); }

void ParameterSlab::adam_step(const AdamConfig& config, int64_t step) {
  STREHL_REQUIRE(step >= 1, "Adam step counts from 1, got ", step);
  adam_update(context(), parameter_count_, values(), grads(), adam_m(), adam_v(), adam_scalars(config, step));
}

void ParameterSlab::adam_step(const AdamConfig& config) {
  STREHL_REQUIRE(allocated(), "Adam step on a parameter slab that is not allocated");
  int64_t* step = device_step_.data();
  auto* scalars = reinterpret_cast<AdamScalars*>(device_scalars_.data());
  for_each(context(), 1, [=] STREHL_HD(int64_t) { scalars[0] = adam_scalars(config, ++step[0]); });
  adam_update(context(), parameter_count_, values(), grads(), adam_m(), adam_v(), scalars);
}

void ParameterSlab::set_adam_step(int64_t step) {
  STREHL_REQUIRE(allocated() && step >= 0, "Adam step count ", step, " (must be >= 0, on an allocated slab)");
  context().copy_to_device(device_step_.data(), &step, sizeof(step));
}

}  // namespace strehl::nn
