// The SAC networks (nn/sac_policy.h, nn/sac_critic.h) on the CPU: the authors' key names, shapes and
// initialisation; the tanh-squashed log-probability on hand-worked values and its element backward
// (clamp included) against finite differences; the noise keyed by (seed, counter); the policy's
// backward through the sampling (fixed noise) and the twin critic's backward to its parameters and to
// the action against finite differences; and both on the GPU against the CPU (skips without a GPU).
#include <cmath>
#include <iterator>

#include "kernels/random.h"
#include "nn/concat.h"
#include "nn/conv_relu_stack.h"
#include "nn/sac_critic.h"
#include "nn/sac_policy.h"
#include "tests/nn_harness.h"
#include "tests/sac_inputs.h"

namespace strehl::nn {
namespace {

using strehl::testing::kSacChannels;
using strehl::testing::kSacGrid;
using strehl::testing::to_host;

// Every bias shifted by U(-0.2, 0.2): the authors' zero biases leave pre-activations at 0 wherever a
// layer's input is 0, and their finite-difference steps would be absolute (harness: eps x RMS).
void shift_biases(const Context& ctx, ParameterSlab& slab) {
  uint32_t seed = 60;
  for (int id = 0; id < int(slab.tensors().size()); ++id) {
    const SlabTensor& t = slab.tensor(id);
    if (t.name.size() < 5 || t.name.compare(t.name.size() - 5, 5, ".bias") != 0) continue;
    auto v = to_host(ctx, slab.value(id), t.shape.count());
    auto shift = testing::random_values(t.shape.count(), seed++, -0.2f, 0.2f);
    for (size_t i = 0; i < v.size(); ++i) v[i] += shift[i];
    ctx.copy_to_device(slab.value(id), v.data(), v.size() * sizeof(float));
  }
}

GaussianPolicyConfig tiny_policy() {
  GaussianPolicyConfig c;
  c.state_channels = kSacChannels;
  c.hidden = 4;
  c.grid_px = kSacGrid;
  c.head_weight_init = Initialiser::normal(0.f, 0.3f);  // zero heads would leave the trunk without gradient
  return c;
}
TwinCriticConfig tiny_critic() { return {kSacChannels, 5, 2, kSacGrid, false}; }

// The policy as a harness layer: state in, [action, log_pi] out (n x 2 x G x G), a fixed noise draw.
struct PolicyUnderTest : testing::LayerUnderTest {
  PolicyUnderTest(ParameterSlab& slab, const GaussianPolicyConfig& c) : policy(slab, c), slab(slab) {}
  ConstTensor forward(const Context& ctx, ConstTensor x) override {
    if (mask.empty()) {  // the slab is allocated and initialised by the first forward
      mask = Buffer<float>::from_host(ctx, {kSacGrid * kSacGrid}, strehl::testing::sac_mask());
      policy.set_mask(mask.data());
      shift_biases(ctx, slab);
    }
    GaussianPolicy::Sample s = policy.sample(ctx, x, PolicyNoise{5, 3});
    return concat.forward(ctx, s.action, s.log_prob);
  }
  ConstTensor backward(const Context& ctx, ConstTensor, ConstTensor dy) override {
    auto [action_grad, log_prob_grad] = concat.backward(ctx, dy);
    policy.backward(ctx, action_grad, log_prob_grad);
    return {};  // the state is data
  }
  GaussianPolicy policy;
  ParameterSlab& slab;
  ChannelConcat concat;
  Buffer<float> mask;
};

// The twin critic as a harness layer: action in (a fixed random state inside), [Q1, Q2] out.
struct CriticUnderTest : testing::LayerUnderTest {
  CriticUnderTest(ParameterSlab& slab, const TwinCriticConfig& c) : critic(slab, c), slab(slab) {}
  ConstTensor forward(const Context& ctx, ConstTensor x) override {
    const Dims s{x.dims.n, kSacChannels, kSacGrid, kSacGrid};
    if (state.empty()) {
      state = Buffer<float>::from_host(ctx, {s.count()}, testing::random_values(s.count(), 21));
      mask = Buffer<float>::from_host(ctx, {kSacGrid * kSacGrid}, strehl::testing::sac_mask());
      critic.set_mask(mask.data());
      shift_biases(ctx, slab);
    }
    TwinCritic::Values q = critic.forward(ctx, {state.data(), s}, x);
    return concat.forward(ctx, q.q1, q.q2);
  }
  ConstTensor backward(const Context& ctx, ConstTensor, ConstTensor dy) override {
    auto [q1_grad, q2_grad] = concat.backward(ctx, dy);
    return critic.backward(ctx, q1_grad, q2_grad, InputGrad::compute);
  }
  TwinCritic critic;
  ParameterSlab& slab;
  ChannelConcat concat;
  Buffer<float> state, mask;
};

testing::LayerFactory policy_factory(const GaussianPolicyConfig& c) {
  return [c](ParameterSlab& slab) -> std::unique_ptr<testing::LayerUnderTest> {
    return std::make_unique<PolicyUnderTest>(slab, c);
  };
}
testing::LayerFactory critic_factory(const TwinCriticConfig& c) {
  return [c](ParameterSlab& slab) -> std::unique_ptr<testing::LayerUnderTest> {
    return std::make_unique<CriticUnderTest>(slab, c);
  };
}

TEST(SacNetworks, PaperShapesAndKeys) {
  ParameterSlab policy_slab, critic_slab;
  GaussianPolicy policy(policy_slab, GaussianPolicyConfig{});
  TwinCritic critic(critic_slab, TwinCriticConfig{});
  auto shape = [](ParameterSlab& s, const char* name) {
    const int id = s.find(name);
    return id < 0 ? Shape{} : s.tensor(id).shape;
  };
  EXPECT_EQ(shape(policy_slab, "pi_list.0.weight"), (Shape{64, 10, 3, 3}));
  EXPECT_EQ(shape(policy_slab, "pi_list.2.weight"), (Shape{64, 64, 3, 3}));
  EXPECT_EQ(shape(policy_slab, "mean_out.weight"), (Shape{1, 64, 3, 3}));
  EXPECT_EQ(shape(policy_slab, "log_std_out.bias"), (Shape{1}));
  EXPECT_EQ(shape(policy_slab, "mask_valid_actuators"), (Shape{1, 40, 40}));
  EXPECT_LT(policy_slab.find("pi_list.3.weight"), 0);
  EXPECT_EQ(shape(critic_slab, "q1_list.0.weight"), (Shape{64, 11, 3, 3}));
  EXPECT_EQ(shape(critic_slab, "q2_list.1.weight"), (Shape{64, 64, 3, 3}));
  EXPECT_EQ(shape(critic_slab, "q2_list.2.weight"), (Shape{1, 64, 3, 3}));
  EXPECT_EQ(shape(critic_slab, "q1_list.2.bias"), (Shape{1}));
  EXPECT_LT(critic_slab.find("q1_list.3.weight"), 0);
  auto trainable = [](const ParameterSlab& s) {
    int64_t n = 0;
    for (const SlabTensor& t : s.tensors()) n += t.trainable ? t.shape.count() : 0;
    return n;
  };
  // Policy: 10*64*9 + 64 + 2 (64*64*9 + 64) + 2 (64*9 + 1); critic: 2 (11*64*9 + 64 + 64*64*9 + 64 + 64*9 + 1).
  EXPECT_EQ(trainable(policy_slab), 80834);
  EXPECT_EQ(trainable(critic_slab), 87810);
}

TEST(SacNetworks, PolicyStartsAsTheAuthors) {
  // Xavier trunk, zero biases, zero heads with log_std bias -1: mean 0, std exp(-1) everywhere.
  auto ctx = strehl::testing::cpu_context();
  GaussianPolicyConfig c = tiny_policy();
  c.head_weight_init = Initialiser::zeros();
  ParameterSlab slab;
  GaussianPolicy policy(slab, c);
  slab.allocate(*ctx);
  slab.initialise(3);
  auto mask_host = strehl::testing::sac_mask();
  auto mask = Buffer<float>::from_host(*ctx, {int64_t(mask_host.size())}, mask_host);
  policy.set_mask(mask.data());
  for (const SlabTensor& t : slab.tensors()) {
    const float* v = slab.value(slab.find(t.name));
    const bool trunk_weight = t.name.rfind("pi_list", 0) == 0 && t.shape.rank() == 4;
    // xavier_uniform: bound sqrt(6 / (fan_in + fan_out)), fans = channels x 9
    const double bound = trunk_weight ? std::sqrt(6.0 / (9.0 * double(t.shape[0] + t.shape[1]))) : 0;
    double largest = 0;
    for (int64_t i = 0; i < t.shape.count(); ++i) largest = std::max(largest, std::fabs(double(v[i])));
    if (trunk_weight) {
      EXPECT_LE(largest, bound * (1 + 1e-6)) << t.name;
      EXPECT_GT(largest, 0.5 * bound) << t.name;
    } else if (t.name == "log_std_out.bias") {
      EXPECT_EQ(v[0], -1.f);
    } else if (t.name != "mask_valid_actuators") {
      EXPECT_EQ(largest, 0.0) << t.name;
    }
  }
  const Dims s{2, kSacChannels, kSacGrid, kSacGrid};
  auto state = Buffer<float>::from_host(*ctx, {s.count()}, testing::random_values(s.count(), 8));
  GaussianPolicy::Sample sample = policy.sample(*ctx, {state.data(), s}, PolicyNoise{11, 4});
  auto action = to_host(*ctx, sample.action.data, sample.action.dims.count());
  const RandomKey key{11, uint32_t(RandomStream::policy_noise)};
  const int64_t plane = kSacGrid * kSacGrid;
  for (int64_t i = 0; i < int64_t(action.size()); ++i) {
    const double expected = std::tanh(std::exp(-1.0) * float(standard_normal(key, 4, uint32_t(i))));
    EXPECT_NEAR(action[i], mask_host[i % plane] * expected, 1e-6) << i;
  }
  auto mean_action = to_host(*ctx, policy.deterministic_action(*ctx, {state.data(), s}).data, action.size());
  for (float a : mean_action) EXPECT_EQ(a, 0.f);
}

TEST(SacNetworks, NoiseKeyedBySeedAndCounter) {
  auto ctx = strehl::testing::cpu_context();
  const int64_t n = 100000;
  auto draw = [&](PolicyNoise noise) {
    Buffer<float> eps(*ctx, {n});
    draw_policy_noise(*ctx, n, noise, eps.data());
    return eps.download();
  };
  auto counter = Buffer<uint64_t>::from_host(*ctx, {1}, {7});
  const auto base = draw({3, 7});
  EXPECT_EQ(draw({3, 0, counter.data()}), base);  // the device counter reads as the host one
  EXPECT_NE(draw({3, 8}), base);
  EXPECT_NE(draw({4, 7}), base);
  const RandomKey key{3, uint32_t(RandomStream::policy_noise)};
  double sum = 0, squares = 0;
  for (int64_t i = 0; i < n; ++i) {
    ASSERT_EQ(base[i], float(standard_normal(key, 7, uint32_t(i)))) << i;
    sum += base[i];
    squares += double(base[i]) * base[i];
  }
  EXPECT_NEAR(sum / n, 0.0, 0.01);
  EXPECT_NEAR(squares / n, 1.0, 0.02);
}

struct SquashCase {
  float mean, log_std, eps, mask;
  double action, log_prob;  // worked in double: s = e^clamp(l), x = mu + s eps, the formula of sac_policy.h
};

TEST(SacNetworks, TanhLogProbabilityOnHandWorkedValues) {
  const SquashCase cases[] = {
      // s = e^-1, x = 0.3 + 0.5 e^-1 = 0.48394, y = 0.44939: -0.125 + 1 - 0.91894 - log(0.79806) = 0.18164
      {0.3f, -1.f, 0.5f, 1.f, 0.44939324744361586, 0.18163833979680774},
      // log_std 5 clamped to 2: x = -0.2 - 0.1 e^2 = -0.93891
      {-0.2f, 5.f, -0.1f, 1.f, -0.7347190326084558, -2.147839962285118},
      // log_std -25 clamped to -20, eps 0: x = mu, log_pi = 20 - 0.91894 - log(1 - tanh(0.1)^2 + 1e-5)
      {0.1f, -25.f, 0.f, 1.f, 0.09966799462495582, 19.09103474415585},
      {1.f, 0.f, 1.f, 1.f, 0.9640275800758169, 1.2309254303628823},
      {1.f, 0.f, 1.f, 0.f, 0.0, 0.0},  // off the mask
  };
  auto ctx = strehl::testing::cpu_context();
  const int n = int(std::size(cases));
  std::vector<float> mean, log_std, eps, mask, action(n), log_prob(n);
  for (const SquashCase& c : cases) {
    mean.push_back(c.mean), log_std.push_back(c.log_std), eps.push_back(c.eps), mask.push_back(c.mask);
  }
  const SquashConfig config{-20.f, 2.f, 1e-5f};
  squash_gaussian(*ctx, n, n, mean.data(), log_std.data(), eps.data(), mask.data(), config, action.data(),
                  log_prob.data());
  for (int i = 0; i < n; ++i) {
    EXPECT_NEAR(action[i], cases[i].action, 1e-6) << "case " << i;
    EXPECT_NEAR(log_prob[i], cases[i].log_prob, 2e-6 * std::max(1.0, std::fabs(cases[i].log_prob))) << "case " << i;
  }
}

TEST(SacNetworks, SquashBackwardMatchesFiniteDifferences) {
  // L = ga action + gl log_pi per element; central differences in double of the float forward.
  auto ctx = strehl::testing::cpu_context();
  const SquashConfig config{-20.f, 2.f, 1e-5f};
  const float points[][3] = {{0.3f, -1.f, 0.5f}, {-0.7f, 0.4f, -1.3f}, {1.2f, -2.5f, 0.8f},
                             {0.2f, 3.f, 0.1f},  {0.1f, -24.f, 0.f}};  // the last two clamped
  // (eps = 0 below the clamp: at s = e^-20, x - mu rounds to 0 or an ulp of mu, a jump of log_pi in float)
  const float ga = 0.7f, gl = -0.4f, m = 1.f;
  auto loss = [&](float mu, float l, float eps) {
    float a, lp;
    squash_gaussian(*ctx, 1, 1, &mu, &l, &eps, &m, config, &a, &lp);
    return double(ga) * a + double(gl) * lp;
  };
  for (const auto& p : points) {
    float mean_grad, log_std_grad;
    squash_gaussian_backward(*ctx, 1, 1, &p[0], &p[1], &p[2], &m, config, &ga, &gl, &mean_grad, &log_std_grad);
    const float h = 1e-3f;
    const double d_mean = (loss(p[0] + h, p[1], p[2]) - loss(p[0] - h, p[1], p[2])) / (2.0 * h);
    const double d_log_std = (loss(p[0], p[1] + h, p[2]) - loss(p[0], p[1] - h, p[2])) / (2.0 * h);
    EXPECT_NEAR(mean_grad, d_mean, 1e-3 * std::max(1.0, std::fabs(d_mean))) << p[0] << " " << p[1];
    EXPECT_NEAR(log_std_grad, d_log_std, 1e-3 * std::max(1.0, std::fabs(d_log_std))) << p[0] << " " << p[1];
    if (p[1] > 2.f || p[1] < -20.f) EXPECT_EQ(log_std_grad, 0.f);
  }
}

// Steps of 1e-3 x RMS: few pre-activations cross a ReLU kink, float noise stays near 1e-3 relative.
constexpr float kStep = 1e-3f;

TEST(SacNetworks, PolicyBackwardThroughSamplingMatchesFiniteDifferences) {
  const Dims state{2, kSacChannels, kSacGrid, kSacGrid};
  auto e = testing::check_gradients(policy_factory(tiny_policy()), state, testing::random_values(state.count(), 4),
                                    kStep, 11, 60);
  EXPECT_LT(e.parameters, testing::kFiniteDifference) << e.worst;
}

TEST(SacNetworks, CriticBackwardMatchesFiniteDifferences) {
  const Dims action{2, 1, kSacGrid, kSacGrid};
  auto e = testing::check_gradients(critic_factory(tiny_critic()), action, testing::random_values(action.count(), 5),
                                    kStep, 12, 60);
  EXPECT_LT(e.parameters, testing::kFiniteDifference) << e.worst;
  EXPECT_LT(e.input, testing::kFiniteDifference) << "d/d action";
  EXPECT_GT(e.input + e.parameters, 0.0);
}

TEST(SacNetworks, CriticStacksAreIndependentAndMasked) {
  auto ctx = strehl::testing::cpu_context();
  ParameterSlab slab;
  auto layer = critic_factory(tiny_critic())(slab);
  slab.allocate(*ctx);
  slab.initialise(9);
  const Dims a{3, 1, kSacGrid, kSacGrid};
  auto action = Buffer<float>::from_host(*ctx, {a.count()}, testing::random_values(a.count(), 2));
  ConstTensor q = layer->forward(*ctx, {action.data(), a});
  auto values = to_host(*ctx, q.data, q.dims.count());
  const auto mask = strehl::testing::sac_mask();
  const int64_t plane = a.plane();
  double difference = 0;
  for (int n = 0; n < a.n; ++n)
    for (int64_t p = 0; p < plane; ++p) {
      const float q1 = values[(n * 2 + 0) * plane + p], q2 = values[(n * 2 + 1) * plane + p];
      if (mask[p] == 0.f) {
        EXPECT_EQ(q1, 0.f);
        EXPECT_EQ(q2, 0.f);
      }
      difference += std::fabs(q1 - q2);
    }
  EXPECT_GT(difference, 1e-3);  // different initial draws
}

void expect_runs_agree(const testing::LayerRun& gpu, const testing::LayerRun& cpu, const std::string& name) {
  using strehl::testing::relative_l2;
  EXPECT_LT(relative_l2(gpu.output, cpu.output), testing::kLayerParity) << name << ": output";
  EXPECT_LT(relative_l2(gpu.input_grad, cpu.input_grad), testing::kLayerParity) << name << ": input gradient";
  EXPECT_LT(relative_l2(gpu.parameter_grads, cpu.parameter_grads), testing::kLayerParity) << name << ": gradients";
  EXPECT_LT(relative_l2(gpu.values, cpu.values), 1e-6) << name << ": initial values";
}

// The acting trunk with each stage's bias and ReLU inside the next stage's im2col (ConvReluStack::forward_inference)
// against forward(): the same bits at batches 1 and 4, on ctx; a backward after it is refused.
void expect_folded_trunk_gives_the_same_bits(const Context& ctx) {
  ConvReluStackConfig c{kSacChannels, 8, 3};
  c.small_batch_gemm = true;  // as the policy's trunk
  ParameterSlab slab;
  ConvReluStack stack(slab, "pi_list", c);
  slab.allocate(ctx);
  slab.initialise(9);
  shift_biases(ctx, slab);  // biases of either sign, so the ReLUs cut
  for (int n : {1, 4}) {
    const Dims x{n, kSacChannels, kSacGrid, kSacGrid};
    const auto in = Buffer<float>::from_host(ctx, {x.count()}, testing::random_values(x.count(), 23));
    const std::vector<float> plain = to_host(ctx, stack.forward(ctx, {in.data(), x}).data, int64_t(n) * 8 * kSacGrid * kSacGrid);
    const ConstTensor f = stack.forward_inference(ctx, {in.data(), x});
    ASSERT_EQ(f.dims, (Dims{n, 8, kSacGrid, kSacGrid}));
    const std::vector<float> folded = to_host(ctx, f.data, f.dims.count());
    EXPECT_EQ(folded, plain) << "batch " << n;
    int64_t zeros = 0;
    for (float v : plain) zeros += v == 0.f;
    EXPECT_GT(zeros, 0) << "the ReLUs cut";
    EXPECT_LT(zeros, int64_t(plain.size())) << "a non-trivial output";
    EXPECT_THROW(stack.backward(ctx, f, InputGrad::skip), Error) << "backward after forward_inference()";
  }
}

TEST(SacNetworks, FoldedTrunkGivesTheSameBits) { expect_folded_trunk_gives_the_same_bits(*strehl::testing::cpu_context()); }

TEST(SacParity, FoldedTrunkGivesTheSameBits) {
  STREHL_GPU_OR_SKIP(gpu);
  expect_folded_trunk_gives_the_same_bits(*gpu);
}

TEST(SacParity, NetworksForwardAndBackward) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  GaussianPolicyConfig policy = tiny_policy();
  policy.hidden = 8;
  TwinCriticConfig critic = tiny_critic();
  critic.hidden = 8;
  const Dims state{4, kSacChannels, kSacGrid, kSacGrid}, action{4, 1, kSacGrid, kSacGrid};
  const std::pair<const char*, std::pair<testing::LayerFactory, Dims>> cases[] = {
      {"policy", {policy_factory(policy), state}}, {"critic", {critic_factory(critic), action}}};
  for (const auto& [name, c] : cases) {
    auto x = testing::random_values(c.second.count(), 6);
    auto dy = testing::random_values(2 * action.count(), 7);
    expect_runs_agree(testing::run_layer(*gpu, c.first, c.second, x, dy, 2),
                      testing::run_layer(*cpu, c.first, c.second, x, dy, 2), name);
  }
}

}  // namespace
}  // namespace strehl::nn
