// The SAC update (rl/sac_agent.h) on tiny networks: the TD target, the actor loss terms and the alpha
// loss on hand-worked values; one update's losses against a re-computation in double written here
// (convolutions as loops, the log-probability from eps directly); each step changes only its own
// parameters, the target moves by tau, Adam's first step is at most lr; update() is the four steps;
// the noise counter and act(); one update of the paper-size networks runs; checkpoints round-trip and
// refuse another grid, width or mask; and two updates on the GPU against the CPU (skips without a GPU).
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <tuple>

#include "kernels/random.h"
#include "rl/sac_agent.h"
#include "rl/sac_state.h"
#include "tests/nn_harness.h"
#include "tests/sac_inputs.h"

namespace strehl {
namespace {

using nn::testing::random_values;
using testing::kSacChannels;
using testing::kSacGrid;
using testing::kSacValid;
using testing::to_host;

constexpr int kPlane = kSacGrid * kSacGrid;
constexpr int kPolicyHidden = 4, kCriticHidden = 5;

SacConfig tiny_config(uint32_t seed = 3) {
  SacConfig c;
  c.state_channels = kSacChannels;
  c.policy_hidden = kPolicyHidden;
  c.critic_hidden = kCriticHidden;
  c.seed = seed;
  return c;
}

struct HostBatch {
  int size;
  std::vector<float> states, actions, rewards, next_states;
};
HostBatch random_batch(int size, uint32_t seed) {
  const auto mask = testing::sac_mask();
  HostBatch b{size, random_values(int64_t(size) * kSacChannels * kPlane, seed),
              random_values(int64_t(size) * kPlane, seed + 1), random_values(int64_t(size) * kPlane, seed + 2, -0.3f, 0.f),
              random_values(int64_t(size) * kSacChannels * kPlane, seed + 3)};
  for (size_t i = 0; i < b.actions.size(); ++i) {
    b.actions[i] *= mask[i % kPlane];
    b.rewards[i] *= mask[i % kPlane];
  }
  return b;
}
struct DeviceBatch {
  DeviceBatch(const Context& ctx, const HostBatch& b)
      : size(b.size),
        states(Buffer<float>::from_host(ctx, {int64_t(b.states.size())}, b.states)),
        actions(Buffer<float>::from_host(ctx, {int64_t(b.actions.size())}, b.actions)),
        rewards(Buffer<float>::from_host(ctx, {int64_t(b.rewards.size())}, b.rewards)),
        next_states(Buffer<float>::from_host(ctx, {int64_t(b.next_states.size())}, b.next_states)) {}
  SacBatch view() const { return {states.data(), actions.data(), rewards.data(), next_states.data(), size}; }
  int size;
  Buffer<float> states, actions, rewards, next_states;
};

// An agent on ctx with the test mask and random policy heads (zero heads leave the trunk without gradient).
struct TestAgent {
  TestAgent(const Context& ctx, const SacConfig& config, std::vector<float> mask_values = testing::sac_mask(),
            int grid = kSacGrid)
      : mask(Buffer<float>::from_host(ctx, {int64_t(mask_values.size())}, mask_values)),
        agent(ctx, config, grid, mask.data()) {
    nn::ParameterSlab& slab = agent.policy_slab();
    uint32_t seed = 40;
    for (const char* name : {"mean_out.weight", "log_std_out.weight"}) {
      const int id = slab.find(name);
      ctx.copy_to_device(slab.value(id), random_values(slab.tensor(id).shape.count(), seed++, -0.5f, 0.5f).data(),
                         sizeof(float) * slab.tensor(id).shape.count());
    }
  }
  Buffer<float> mask;
  SacAgent agent;
};

// Every tensor of a slab by name, in double: values, or the Adam moments with `moments`.
using Weights = std::map<std::string, std::vector<double>>;
Weights weights_of(nn::ParameterSlab& slab, bool moments = false) {
  Weights w;
  for (int id = 0; id < int(slab.tensors().size()); ++id) {
    const nn::SlabTensor& t = slab.tensor(id);
    if (moments && !t.trainable) continue;
    auto put = [&](const std::string& key, const float* p) {
      auto h = to_host(slab.context(), p, t.shape.count());
      w[key] = std::vector<double>(h.begin(), h.end());
    };
    if (!moments) put(t.name, slab.value(id));
    else put(t.name + ".m", slab.adam_m() + t.offset), put(t.name + ".v", slab.adam_v() + t.offset);
  }
  return w;
}
double max_difference(const std::vector<double>& a, const std::vector<double>& b) {
  double d = 0;
  for (size_t i = 0; i < a.size(); ++i) d = std::max(d, std::fabs(a[i] - b[i]));
  return d;
}
std::vector<double> flatten(const Weights& w) {
  std::vector<double> out;
  for (const auto& [name, v] : w) out.insert(out.end(), v.begin(), v.end());
  return out;
}

// ---- The independent re-computation (double, plain loops) ----

using Vector = std::vector<double>;
// 3x3, stride 1, padding 1 on G x G: x is n x cin x G x G, w cout x cin x 3 x 3.
Vector conv3x3(const Vector& x, int n, int cin, const Vector& w, const Vector& b, int cout, bool relu) {
  const int G = kSacGrid;
  Vector y(size_t(n) * cout * kPlane);
  for (int s = 0; s < n; ++s)
    for (int o = 0; o < cout; ++o)
      for (int r = 0; r < G; ++r)
        for (int c = 0; c < G; ++c) {
          double acc = b[o];
          for (int i = 0; i < cin; ++i)
            for (int kr = 0; kr < 3; ++kr)
              for (int kc = 0; kc < 3; ++kc) {
                const int rr = r + kr - 1, cc = c + kc - 1;
                if (rr < 0 || rr >= G || cc < 0 || cc >= G) continue;
                acc += w[((o * cin + i) * 3 + kr) * 3 + kc] * x[((s * cin + i) * G + rr) * G + cc];
              }
          y[((s * cout + o) * G + r) * G + c] = relu && acc < 0 ? 0 : acc;
        }
  return y;
}

Vector to_double(const std::vector<float>& v) { return Vector(v.begin(), v.end()); }

struct PolicyOut {
  Vector action, log_prob;
};
// The policy's sample with the noise of counter `step`: mean and log_std heads on a ReLU trunk, then
// s = e^clamp(l), x = mu + s eps, log_pi = -eps^2 / 2 - log s - log sqrt(2 pi) - log(1 - tanh(x)^2 + 1e-5).
PolicyOut policy_reference(const Weights& w, const std::vector<float>& state, int n, uint32_t seed, uint64_t step) {
  Vector x = to_double(state);
  int channels = kSacChannels;
  for (int i = 0; i < 3; ++i) {
    const std::string name = "pi_list." + std::to_string(i);
    x = conv3x3(x, n, channels, w.at(name + ".weight"), w.at(name + ".bias"), kPolicyHidden, true);
    channels = kPolicyHidden;
  }
  const Vector mean = conv3x3(x, n, channels, w.at("mean_out.weight"), w.at("mean_out.bias"), 1, false);
  const Vector log_std = conv3x3(x, n, channels, w.at("log_std_out.weight"), w.at("log_std_out.bias"), 1, false);
  const auto mask = testing::sac_mask();
  const RandomKey key{seed, uint32_t(RandomStream::policy_noise)};
  PolicyOut out{Vector(mean.size()), Vector(mean.size())};
  for (size_t i = 0; i < mean.size(); ++i) {
    const double eps = float(standard_normal(key, step, uint32_t(i)));
    const double l = std::min(2.0, std::max(-20.0, log_std[i])), s = std::exp(l);
    const double y = std::tanh(mean[i] + s * eps);
    const double m = mask[i % kPlane];
    out.action[i] = m * y;
    out.log_prob[i] = m * (-0.5 * eps * eps - l - 0.5 * std::log(2 * M_PI) - std::log(1 - y * y + 1e-5));
  }
  return out;
}

// Q of stack `prefix` (q1_list or q2_list) on concat(state, action), masked.
Vector q_reference(const Weights& w, const std::string& prefix, const std::vector<float>& state, const Vector& action,
                   int n) {
  const int C = kSacChannels + 1;
  Vector x(size_t(n) * C * kPlane);
  for (int s = 0; s < n; ++s)
    for (int p = 0; p < kPlane; ++p) {
      for (int c = 0; c < kSacChannels; ++c) x[(s * C + c) * kPlane + p] = state[(s * kSacChannels + c) * kPlane + p];
      x[(s * C + kSacChannels) * kPlane + p] = action[s * kPlane + p];
    }
  x = conv3x3(x, n, C, w.at(prefix + ".0.weight"), w.at(prefix + ".0.bias"), kCriticHidden, true);
  x = conv3x3(x, n, kCriticHidden, w.at(prefix + ".1.weight"), w.at(prefix + ".1.bias"), kCriticHidden, true);
  x = conv3x3(x, n, kCriticHidden, w.at(prefix + ".2.weight"), w.at(prefix + ".2.bias"), 1, false);
  const auto mask = testing::sac_mask();
  for (size_t i = 0; i < x.size(); ++i) x[i] *= mask[i % kPlane];
  return x;
}

// y = r + gamma (min(Q1', Q2') - alpha log_pi') with the target's weights and the sample of counter `step`.
Vector td_reference(const Weights& policy, const Weights& target, const HostBatch& b, double gamma, double alpha,
                    uint32_t seed, uint64_t step) {
  const PolicyOut next = policy_reference(policy, b.next_states, b.size, seed, step);
  const Vector q1 = q_reference(target, "q1_list", b.next_states, next.action, b.size);
  const Vector q2 = q_reference(target, "q2_list", b.next_states, next.action, b.size);
  Vector y(q1.size());
  for (size_t i = 0; i < y.size(); ++i) y[i] = b.rewards[i] + gamma * (std::min(q1[i], q2[i]) - alpha * next.log_prob[i]);
  return y;
}
// MSE(Q1, y) + MSE(Q2, y) over every pixel; also returns the two terms.
std::array<double, 3> critic_loss_reference(const Weights& critic, const HostBatch& b, const Vector& y) {
  const Vector a = to_double(b.actions);
  const Vector q1 = q_reference(critic, "q1_list", b.states, a, b.size);
  const Vector q2 = q_reference(critic, "q2_list", b.states, a, b.size);
  double l1 = 0, l2 = 0;
  for (size_t i = 0; i < y.size(); ++i) l1 += (q1[i] - y[i]) * (q1[i] - y[i]), l2 += (q2[i] - y[i]) * (q2[i] - y[i]);
  l1 /= double(y.size()), l2 /= double(y.size());
  return {l1 + l2, l1, l2};
}
// mean(alpha log_pi - min(Q1, Q2)) and the per-sample sums of log_pi.
std::pair<double, Vector> actor_loss_reference(const Weights& policy, const Weights& critic, const HostBatch& b,
                                               double alpha, uint32_t seed, uint64_t step) {
  const PolicyOut a = policy_reference(policy, b.states, b.size, seed, step);
  const Vector q1 = q_reference(critic, "q1_list", b.states, a.action, b.size);
  const Vector q2 = q_reference(critic, "q2_list", b.states, a.action, b.size);
  double loss = 0;
  Vector sums(size_t(b.size), 0.0);
  for (size_t i = 0; i < q1.size(); ++i) {
    loss += alpha * a.log_prob[i] - std::min(q1[i], q2[i]);
    sums[i / kPlane] += a.log_prob[i];
  }
  return {loss / double(q1.size()), sums};
}

void expect_relative(double value, double expected, double tolerance, const char* what) {
  EXPECT_NEAR(value, expected, tolerance * std::max(1e-3, std::fabs(expected))) << what;
}

// ---- Kernels on hand-worked values ----

TEST(SacUpdate, TdTargetOnHandWorkedValues) {
  auto ctx = testing::cpu_context();
  // alpha = 0.2, gamma = 0.1: y = r + 0.1 (min(q1, q2) - 0.2 log_pi)
  const float r[] = {-0.5f, 0.1f, 0.f, -0.2f}, q1[] = {1.f, -0.3f, 0.f, 0.5f}, q2[] = {0.8f, 0.2f, 0.f, 0.5f};
  const float log_prob[] = {2.f, -1.5f, 0.f, 0.5f}, log_alpha = std::log(0.2f);
  const double expected[] = {-0.5 + 0.1 * (0.8 - 0.4), 0.1 + 0.1 * (-0.3 + 0.3), 0.0, -0.2 + 0.1 * (0.5 - 0.1)};
  float y[4];
  sac_td_target(*ctx, 4, 0.1f, r, q1, q2, log_prob, &log_alpha, y);
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(y[i], expected[i], 1e-7) << i;
}

TEST(SacUpdate, ActorTermsOnHandWorkedValues) {
  auto ctx = testing::cpu_context();
  // alpha = 0.2 over 4 pixels: term = (0.2 log_pi - min(q1, q2)) / 4; the smaller Q takes -1/4, a tie half each.
  const float log_prob[] = {1.f, -2.f, 1.5f, 0.f}, q1[] = {0.5f, 0.3f, 0.4f, 0.f}, q2[] = {0.7f, -0.1f, 0.4f, 0.f};
  const float log_alpha = std::log(0.2f);
  float terms[4], g_lp[4], g1[4], g2[4];
  sac_actor_terms(*ctx, 4, log_prob, q1, q2, &log_alpha, terms, g_lp, g1, g2);
  const double expected_terms[] = {-0.075, -0.075, -0.025, 0.0};
  const double expected_g1[] = {-0.25, 0, -0.125, -0.125}, expected_g2[] = {0, -0.25, -0.125, -0.125};
  for (int i = 0; i < 4; ++i) {
    EXPECT_NEAR(terms[i], expected_terms[i], 1e-7) << i;
    EXPECT_NEAR(g_lp[i], 0.05, 1e-7) << i;
    EXPECT_EQ(g1[i], float(expected_g1[i])) << i;
    EXPECT_EQ(g2[i], float(expected_g2[i])) << i;
  }
}

TEST(SacUpdate, AlphaLossOnHandWorkedValues) {
  auto ctx = testing::cpu_context();
  // Sums of log_pi 2.5 and 2.0, target entropy -3: -mean(log 0.2 (-0.5, -1.0)) = -0.75 log 5 = -1.20708
  const float sums[] = {2.5f, 2.f}, log_alpha = std::log(0.2f);
  float loss = 0, grad = 0;
  sac_alpha_loss(*ctx, 2, sums, &log_alpha, -3.f, &loss, &grad);
  EXPECT_NEAR(loss, -1.2070784343255752, 1e-6);
  EXPECT_NEAR(grad, 0.75, 1e-7);
}

TEST(SacUpdate, SoftUpdateMovesByTau) {
  auto ctx = testing::cpu_context();
  const float online[] = {1.f, -2.f, 0.5f};
  float target[] = {0.f, 2.f, 0.5f};
  soft_update(*ctx, 3, 0.005, online, target);
  EXPECT_NEAR(target[0], 0.005, 1e-8);
  EXPECT_NEAR(target[1], 2 * 0.995 - 2 * 0.005, 1e-7);
  EXPECT_EQ(target[2], 0.5f);
}

// ---- One update against the re-computation ----

TEST(SacUpdate, OneUpdateMatchesIndependentRecomputation) {
  auto ctx = testing::cpu_context();
  const SacConfig config = tiny_config();
  TestAgent t(*ctx, config);
  SacAgent& agent = t.agent;
  EXPECT_EQ(agent.target_entropy(), -double(kSacValid));
  const HostBatch host = random_batch(3, 70);
  const DeviceBatch batch(*ctx, host);
  const Weights policy0 = weights_of(agent.policy_slab()), critic0 = weights_of(agent.critic_slab());
  const Weights target0 = weights_of(agent.target_slab()), alpha0 = weights_of(agent.alpha_slab());
  EXPECT_EQ(flatten(target0), flatten(critic0));  // the hard copy at start
  const double log_alpha0 = alpha0.at("log_alpha")[0], lr = config.critic_lr;
  EXPECT_NEAR(log_alpha0, std::log(0.2), 1e-7);
  const uint64_t step = agent.read_noise_step();

  // (a) critic: losses as the re-computation; only the critic moves, each value by at most lr (Adam's first step).
  agent.critic_step(batch.view());
  const SacLosses after_critic = agent.read_losses();
  const Vector y = td_reference(policy0, target0, host, config.gamma, std::exp(log_alpha0), config.seed, step);
  const auto expected_critic = critic_loss_reference(critic0, host, y);
  expect_relative(after_critic.critic, expected_critic[0], 1e-5, "critic loss");
  expect_relative(after_critic.q1, expected_critic[1], 1e-5, "Q1 loss");
  expect_relative(after_critic.q2, expected_critic[2], 1e-5, "Q2 loss");
  const Weights critic1 = weights_of(agent.critic_slab());
  EXPECT_EQ(weights_of(agent.policy_slab()), policy0);
  EXPECT_EQ(weights_of(agent.target_slab()), target0);
  EXPECT_EQ(weights_of(agent.alpha_slab()), alpha0);
  for (const auto& [name, v] : critic1) {
    if (name == "mask_valid_actuators") continue;
    EXPECT_GT(max_difference(v, critic0.at(name)), 0.5 * lr) << name;
    EXPECT_LE(max_difference(v, critic0.at(name)), lr + 1e-6) << name;
  }
  EXPECT_LT(critic_loss_reference(critic1, host, y)[0], expected_critic[0]);  // a descent step

  // (b) actor: a fresh sample (the next counter) and the stepped critic; only the policy moves.
  agent.actor_step(batch.view());
  const SacLosses after_actor = agent.read_losses();
  const auto [expected_actor, log_prob_sums] =
      actor_loss_reference(policy0, critic1, host, std::exp(log_alpha0), config.seed, step + 1);
  expect_relative(after_actor.actor, expected_actor, 1e-5, "actor loss");
  const Weights policy1 = weights_of(agent.policy_slab());
  EXPECT_EQ(weights_of(agent.critic_slab()), critic1);
  EXPECT_EQ(weights_of(agent.target_slab()), target0);
  EXPECT_EQ(weights_of(agent.alpha_slab()), alpha0);
  for (const auto& [name, v] : policy1) {
    if (name == "mask_valid_actuators") continue;
    EXPECT_GT(max_difference(v, policy0.at(name)), 0.5 * lr) << name;
    EXPECT_LE(max_difference(v, policy0.at(name)), lr + 1e-6) << name;
  }
  EXPECT_LT(actor_loss_reference(policy1, critic1, host, std::exp(log_alpha0), config.seed, step + 1).first,
            expected_actor);

  // (c) alpha: on the actor's log_pi; Adam's first step moves log_alpha by lr against the gradient's sign.
  agent.alpha_step();
  const SacLosses after_alpha = agent.read_losses();
  double mean_term = 0;
  for (double s : log_prob_sums) mean_term += (s + agent.target_entropy()) / double(log_prob_sums.size());
  expect_relative(after_alpha.alpha_loss, -log_alpha0 * mean_term, 1e-5, "alpha loss");
  const double gradient = -mean_term;
  const double log_alpha1 = weights_of(agent.alpha_slab()).at("log_alpha")[0];
  EXPECT_NEAR(log_alpha1, log_alpha0 - config.alpha_lr * gradient / (std::fabs(gradient) + 1e-8), 1e-6);
  EXPECT_NEAR(after_alpha.alpha, std::exp(log_alpha1), 1e-6);
  EXPECT_EQ(weights_of(agent.policy_slab()), policy1);
  EXPECT_EQ(weights_of(agent.critic_slab()), critic1);

  // (d) target = tau critic + (1 - tau) target.
  agent.target_step();
  const Weights target1 = weights_of(agent.target_slab());
  for (const auto& [name, v] : target1) {
    const std::vector<double>& old = target0.at(name);
    for (size_t i = 0; i < v.size(); ++i)
      ASSERT_NEAR(v[i], name == "mask_valid_actuators" ? old[i] : (1 - config.tau) * old[i] + config.tau * critic1.at(name)[i],
                  1e-7)
          << name << "[" << i << "]";
  }
  EXPECT_EQ(agent.read_noise_step(), step + 2);
  EXPECT_EQ(agent.updates(), 1);
}

TEST(SacUpdate, LaterStepsStillTouchOnlyTheirOwnParameters) {
  // On a second update every slab holds gradients and Adam moments, so a stray optimiser step would show.
  auto ctx = testing::cpu_context();
  TestAgent t(*ctx, tiny_config());
  SacAgent& agent = t.agent;
  const DeviceBatch batch(*ctx, random_batch(2, 80));
  agent.update(batch.view());
  auto snapshot = [&] {
    return std::array<Weights, 4>{weights_of(agent.policy_slab()), weights_of(agent.critic_slab()),
                                  weights_of(agent.target_slab()), weights_of(agent.alpha_slab())};
  };
  auto expect_moved = [](const std::array<Weights, 4>& before, const std::array<Weights, 4>& after, int moved,
                         const char* step) {
    const char* names[] = {"policy", "critic", "target", "log_alpha"};
    for (int k = 0; k < 4; ++k)
      EXPECT_EQ(before[k] != after[k], k == moved) << step << " step, " << names[k];
  };
  auto s0 = snapshot();
  agent.critic_step(batch.view());
  auto s1 = snapshot();
  expect_moved(s0, s1, 1, "critic");
  agent.actor_step(batch.view());
  auto s2 = snapshot();
  expect_moved(s1, s2, 0, "actor");
  agent.alpha_step();
  auto s3 = snapshot();
  expect_moved(s2, s3, 3, "alpha");
  agent.target_step();
  expect_moved(s3, snapshot(), 2, "target");
}

TEST(SacUpdate, UpdateIsTheFourStepsInOrder) {
  auto ctx = testing::cpu_context();
  TestAgent whole(*ctx, tiny_config()), steps(*ctx, tiny_config());
  const DeviceBatch batch(*ctx, random_batch(2, 90));
  whole.agent.update(batch.view());
  steps.agent.critic_step(batch.view());
  steps.agent.actor_step(batch.view());
  steps.agent.alpha_step();
  steps.agent.target_step();
  for (auto slab : {&SacAgent::policy_slab, &SacAgent::critic_slab, &SacAgent::target_slab, &SacAgent::alpha_slab})
    EXPECT_EQ(weights_of((whole.agent.*slab)()), weights_of((steps.agent.*slab)()));
  EXPECT_THROW(steps.agent.alpha_step(), Error);  // no actor step since the last alpha step
}

TEST(SacUpdate, ActAndTheNoiseCounter) {
  auto ctx = testing::cpu_context();
  const SacConfig config = tiny_config(5);
  auto mask_host = testing::sac_mask();
  auto mask = Buffer<float>::from_host(*ctx, {kPlane}, mask_host);
  SacAgent agent(*ctx, config, kSacGrid, mask.data());  // the authors' zero heads: mean 0, log_std -1
  const nn::Dims s{2, kSacChannels, kSacGrid, kSacGrid};
  auto state = Buffer<float>::from_host(*ctx, {s.count()}, random_values(s.count(), 3));
  Buffer<float> action(*ctx, {2 * kPlane});
  EXPECT_EQ(agent.read_noise_step(), 0u);
  agent.act({state.data(), s}, false, action.data());
  EXPECT_EQ(agent.read_noise_step(), 1u);
  const auto sampled = action.download();
  const RandomKey key{config.seed, uint32_t(RandomStream::policy_noise)};
  for (int i = 0; i < 2 * kPlane; ++i)
    EXPECT_NEAR(sampled[i], mask_host[i % kPlane] * std::tanh(std::exp(-1.0) * float(standard_normal(key, 0, i))), 1e-6);
  agent.act({state.data(), s}, true, action.data());
  EXPECT_EQ(agent.read_noise_step(), 1u);
  for (float a : action.download()) EXPECT_EQ(a, 0.f);
  const DeviceBatch batch(*ctx, random_batch(2, 5));
  agent.update(batch.view());
  EXPECT_EQ(agent.read_noise_step(), 3u);
}

TEST(SacUpdate, PaperSizeAgentRunsOneUpdate) {
  // The paper's networks (10 channels, width 64) on a 40 x 40 grid with a disc of actuators, batch 1.
  auto ctx = testing::cpu_context();
  const int G = 40;
  std::vector<float> mask(G * G, 0.f);
  int valid = 0;
  for (int r = 0; r < G; ++r)
    for (int c = 0; c < G; ++c)
      if ((r - 19.5) * (r - 19.5) + (c - 19.5) * (c - 19.5) < 400) mask[r * G + c] = 1.f, ++valid;
  auto device_mask = Buffer<float>::from_host(*ctx, {G * G}, mask);
  SacAgent agent(*ctx, SacConfig{}, G, device_mask.data());
  EXPECT_EQ(agent.target_entropy(), -double(valid));
  const int64_t S = int64_t(kSacStateChannels) * G * G;
  auto s = Buffer<float>::from_host(*ctx, {S}, random_values(S, 1)), n = Buffer<float>::from_host(*ctx, {S}, random_values(S, 2));
  std::vector<float> a = random_values(G * G, 3), r = random_values(G * G, 4, -0.1f, 0.f);
  for (int i = 0; i < G * G; ++i) a[i] *= mask[i], r[i] *= mask[i];
  auto action = Buffer<float>::from_host(*ctx, {G * G}, a), reward = Buffer<float>::from_host(*ctx, {G * G}, r);
  agent.update({s.data(), action.data(), reward.data(), n.data(), 1});
  const SacLosses l = agent.read_losses();
  for (float v : {l.critic, l.q1, l.q2, l.actor, l.alpha_loss}) EXPECT_TRUE(std::isfinite(v));
  EXPECT_GT(l.critic, 0.f);
  // The entropy (about 0.3 a pixel at std e^-1) is far above its target -N: log_alpha steps down by lr.
  EXPECT_NEAR(l.alpha, 0.2 * std::exp(-3e-4), 1e-6);
}

// ---- Checkpoints ----

std::string temp_path(const std::string& name) { return ::testing::TempDir() + "strehl_" + name; }

void expect_refused(SacAgent& agent, const std::string& path, const std::string& names) {
  const Weights before = weights_of(agent.policy_slab());
  try {
    agent.load(path);
    ADD_FAILURE() << "loaded " << path << " into an agent it does not fit";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(names), std::string::npos) << e.what();
  }
  EXPECT_EQ(weights_of(agent.policy_slab()), before);  // nothing written
}

TEST(SacUpdate, CheckpointRoundTripsAndRefusesAnotherGridWidthOrMask) {
  auto ctx = testing::cpu_context();
  const DeviceBatch batch(*ctx, random_batch(2, 30));
  TestAgent a(*ctx, tiny_config()), b(*ctx, tiny_config());  // the noise seed is configuration, not state
  a.agent.update(batch.view());
  a.agent.update(batch.view());
  const std::string path = temp_path("sac_checkpoint.safetensors");
  a.agent.save(path);
  const DeviceBatch other(*ctx, random_batch(2, 31));
  b.agent.update(other.view());  // b differs from a everywhere before the load
  EXPECT_NE(weights_of(a.agent.critic_slab()), weights_of(b.agent.critic_slab()));
  b.agent.load(path);
  for (auto slab : {&SacAgent::policy_slab, &SacAgent::critic_slab, &SacAgent::target_slab, &SacAgent::alpha_slab}) {
    EXPECT_EQ(weights_of((a.agent.*slab)()), weights_of((b.agent.*slab)()));
    EXPECT_EQ(weights_of((a.agent.*slab)(), true), weights_of((b.agent.*slab)(), true));
  }
  EXPECT_EQ(b.agent.updates(), 2);
  EXPECT_EQ(b.agent.read_noise_step(), a.agent.read_noise_step());
  a.agent.update(batch.view());  // the same third step: Adam's moments and step count came back
  b.agent.update(batch.view());
  const SacLosses la = a.agent.read_losses(), lb = b.agent.read_losses();
  EXPECT_EQ(la.critic, lb.critic);
  EXPECT_EQ(la.actor, lb.actor);
  EXPECT_EQ(la.alpha, lb.alpha);
  EXPECT_EQ(weights_of(a.agent.policy_slab()), weights_of(b.agent.policy_slab()));

  std::vector<float> five(25, 1.f);
  TestAgent other_grid(*ctx, tiny_config(), five, 5);
  expect_refused(other_grid.agent, path, "policy.mask_valid_actuators");
  SacConfig wider = tiny_config();
  wider.policy_hidden = 6;
  TestAgent other_width(*ctx, wider);
  expect_refused(other_width.agent, path, "policy.pi_list.0.weight");
  auto mask = testing::sac_mask();
  mask[7] = 0.f;
  TestAgent other_mask(*ctx, tiny_config(), mask);
  expect_refused(other_mask.agent, path, "another actuator mask");
  std::remove(path.c_str());
}

// Two updates and both kinds of action of a tiny agent: losses, actions and every slab.
struct AgentRun {
  std::vector<float> losses, actions;
  std::vector<std::vector<double>> slabs;
};
AgentRun run_two_updates(const Context& ctx, const SacConfig& config, const HostBatch& host) {
  TestAgent t(ctx, config);
  const DeviceBatch batch(ctx, host);
  AgentRun r;
  for (int k = 0; k < 2; ++k) {
    t.agent.update(batch.view());
    const SacLosses l = t.agent.read_losses();
    r.losses.insert(r.losses.end(), {l.critic, l.q1, l.q2, l.actor, l.alpha_loss, l.alpha});
  }
  Buffer<float> action(ctx, {int64_t(host.size) * kPlane});
  const nn::Dims s{host.size, kSacChannels, kSacGrid, kSacGrid};
  for (bool deterministic : {false, true}) {
    t.agent.act({batch.states.data(), s}, deterministic, action.data());
    auto a = action.download();
    r.actions.insert(r.actions.end(), a.begin(), a.end());
  }
  for (auto slab : {&SacAgent::policy_slab, &SacAgent::critic_slab, &SacAgent::target_slab, &SacAgent::alpha_slab})
    r.slabs.push_back(flatten(weights_of((t.agent.*slab)())));
  return r;
}

void expect_same_runs(const AgentRun& a, const AgentRun& b, const std::string& what) {
  using testing::relative_l2;
  for (size_t i = 0; i < b.losses.size(); ++i)
    EXPECT_NEAR(a.losses[i], b.losses[i], 1e-4 * std::max(1e-2f, std::fabs(b.losses[i]))) << what << ": loss " << i;
  EXPECT_LT(relative_l2(a.actions, b.actions), nn::testing::kLayerParity) << what;
  const char* names[] = {"policy", "critic", "target", "log_alpha"};
  for (int k = 0; k < 4; ++k) {
    std::vector<float> g(a.slabs[k].begin(), a.slabs[k].end()), c(b.slabs[k].begin(), b.slabs[k].end());
    EXPECT_LT(relative_l2(g, c), nn::testing::kLayerParity) << what << ": " << names[k];
  }
}

// The channels-last networks (sac.layout: nhwc) compute the same update as the NCHW ones.
TEST(SacUpdate, ChannelsLastMatchesNchw) {
  auto cpu = testing::cpu_context();
  SacConfig last = tiny_config();
  last.channels_last = true;
  const HostBatch host = random_batch(4, 50);
  expect_same_runs(run_two_updates(*cpu, last, host), run_two_updates(*cpu, tiny_config(), host), "channels-last");
}

// ---- Mixed precision (sac.math: bf16) ----

SacConfig bf16_config() {
  SacConfig c = tiny_config();
  c.policy_hidden = c.critic_hidden = 8;  // bf16 trunks take widths in multiples of 8
  c.channels_last = c.bf16 = true;
  return c;
}
const int kBf16Batch = 6;  // above the policy's small batches, which act in fp32 (ConvReluStackConfig::bf16)

// The same update with the trunks' activations in bf16: losses and actions within bf16's precision
// of fp32 (8 significant bits, a few roundings deep), but not equal to them (the bf16 path ran).
TEST(SacUpdate, Bf16FollowsFp32ToBf16Precision) {
  auto cpu = testing::cpu_context();
  const HostBatch host = random_batch(kBf16Batch, 52);
  SacConfig fp32 = bf16_config();
  fp32.bf16 = false;
  const AgentRun a = run_two_updates(*cpu, bf16_config(), host), b = run_two_updates(*cpu, fp32, host);
  for (size_t i = 0; i < b.losses.size(); ++i)
    EXPECT_NEAR(a.losses[i], b.losses[i], 3e-2 * std::max(0.1f, std::fabs(b.losses[i]))) << "loss " << i;
  EXPECT_NE(a.losses, b.losses);
  EXPECT_LT(testing::relative_l2(a.actions, b.actions), 3e-2);
  for (int k = 0; k < 4; ++k) {
    std::vector<float> x(a.slabs[k].begin(), a.slabs[k].end()), y(b.slabs[k].begin(), b.slabs[k].end());
    EXPECT_LT(testing::relative_l2(x, y), 1e-3) << "slab " << k;
  }
}

TEST(SacUpdate, Bf16NeedsChannelsLastAndWidthsOfEight) {
  SacConfigSection s;
  s.math = "bf16";
  EXPECT_TRUE(sac_agent_config(s, 1).bf16 && sac_agent_config(s, 1).channels_last);  // auto layout: NHWC
  for (auto [key, value] : {std::pair<std::string, std::string>{"layout", "nchw"}, {"hidden", "60"}}) {
    SacConfigSection bad = s;
    if (key == "layout") bad.layout = value;
    else bad.hidden = std::stoi(value);
    try {
      sac_agent_config(bad, 1);
      ADD_FAILURE() << "sac.math = bf16 with sac." << key << " = " << value << " was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("sac." + key), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(value), std::string::npos) << e.what();
    }
  }
}

// ---- GPU against CPU ----

TEST(SacParity, TwoUpdatesAndActions) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  const HostBatch host = random_batch(4, 50);
  const AgentRun reference = run_two_updates(*cpu, tiny_config(), host);
  // The GPU in each formulation: NCHW or NHWC, heuristic or measured cuDNN algorithms.
  for (bool last : {false, true})
    for (bool measured : {false, true}) {
      SacConfig config = tiny_config();
      config.channels_last = last;
      config.measured_algorithms = measured;
      expect_same_runs(run_two_updates(*gpu, config, host), reference,
                       std::string(last ? "nhwc" : "nchw") + (measured ? ", measured" : ", heuristic"));
    }
}

// cuDNN's bf16 kernels against the CPU twin (the same rounded operands, sums in another order).
TEST(SacParity, Bf16TwoUpdatesAndActions) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  const HostBatch host = random_batch(kBf16Batch, 53);
  const AgentRun g = run_two_updates(*gpu, bf16_config(), host), c = run_two_updates(*cpu, bf16_config(), host);
  for (size_t i = 0; i < c.losses.size(); ++i)
    EXPECT_NEAR(g.losses[i], c.losses[i], 1e-2 * std::max(0.1f, std::fabs(c.losses[i]))) << "loss " << i;
  EXPECT_LT(testing::relative_l2(g.actions, c.actions), 1e-2);
  for (int k = 0; k < 4; ++k) {
    std::vector<float> x(g.slabs[k].begin(), g.slabs[k].end()), y(c.slabs[k].begin(), c.slabs[k].end());
    EXPECT_LT(testing::relative_l2(x, y), 1e-3) << "slab " << k;
  }
}

// The update replayed as a CUDA graph (STREHL_SAC_GRAPH=1) gives the eager update's bits: new batch
// contents in the same buffers, acts between the updates, the Adam counts advancing on the device.
TEST(SacParity, GraphedUpdatesGiveTheEagerBits) {
  STREHL_GPU_OR_SKIP(gpu);
  for (bool last : {false, true}) {
    SacConfig config = tiny_config();
    config.channels_last = last;
    setenv("STREHL_SAC_GRAPH", "1", 1);
    TestAgent graphed(*gpu, config);
    setenv("STREHL_SAC_GRAPH", "0", 1);
    TestAgent eager(*gpu, config);
    unsetenv("STREHL_SAC_GRAPH");
    DeviceBatch batch(*gpu, random_batch(4, 60));
    const nn::Dims one{1, kSacChannels, kSacGrid, kSacGrid};
    Buffer<float> action(*gpu, {kPlane});
    for (int u = 0; u < 5; ++u) {
      const HostBatch next = random_batch(4, 61 + u);
      gpu->copy_to_device(batch.states.data(), next.states.data(), sizeof(float) * next.states.size());
      gpu->copy_to_device(batch.rewards.data(), next.rewards.data(), sizeof(float) * next.rewards.size());
      for (TestAgent* t : {&graphed, &eager}) {
        t->agent.update(batch.view());
        t->agent.act({batch.states.data(), one}, false, action.data());
      }
    }
    const std::string layout = last ? "nhwc" : "nchw";
    for (auto slab : {&SacAgent::policy_slab, &SacAgent::critic_slab, &SacAgent::target_slab, &SacAgent::alpha_slab})
      EXPECT_EQ(weights_of((graphed.agent.*slab)(), true), weights_of((eager.agent.*slab)(), true)) << layout;
    const SacLosses a = graphed.agent.read_losses(), b = eager.agent.read_losses();
    EXPECT_EQ(a.critic, b.critic) << layout;
    EXPECT_EQ(a.actor, b.actor) << layout;
    EXPECT_EQ(a.alpha, b.alpha) << layout;
    EXPECT_EQ(graphed.agent.updates(), 5) << layout;
    EXPECT_EQ(graphed.agent.read_noise_step(), eager.agent.read_noise_step()) << layout;
  }
}

}  // namespace
}  // namespace strehl
