// One SAC agent (SPEC.md section 5; paper_code.md section 5, "Update rule"): the Gaussian policy,
// the twin critic and its target, log_alpha, and three Adam optimisers (PyTorch's rule, the slab's
// one-kernel Adam). update() runs the authors' order on a batch (s, a, r, s') of B transitions:
//   critic  a' ~ pi(s'), y = r + gamma (min(Q1', Q2')(s', a') - alpha log_pi(a'|s')) per pixel (no
//           gradient through y); loss = MSE(Q1, y) + MSE(Q2, y) over all B x 1 x G x G pixels
//   actor   a~ ~ pi(s) (a fresh sample), loss = mean over B x G x G of (alpha log_pi - min(Q1, Q2)(s, a~));
//           only the policy steps (this pass's critic gradients stay in the critic slab, never applied,
//           until the next critic step zeroes them)
//   alpha   loss = -mean_b(log_alpha (sum_pixels log_pi_b + target_entropy)), log_pi of the actor's
//           sample, detached; target_entropy = -entropy_factor x (valid actuators)
//   target  target = tau online + (1 - tau) target over the critic's values, one kernel
// alpha = exp(log_alpha) as it stands at the start of the update (log_alpha starts at log 0.2).
// The policy noise counter is a device word: act(sampled) uses it once, update() twice (critic
// step c, actor step c + 1), each use then advances it. Nothing in update() reads the host and no
// pointer changes once shapes are fixed; for CUDA-graph capture the one gap is the slab's Adam, which
// bakes its step's bias corrections into the launch arguments.
// Memory at B = 256, G = 40, width 64: one activation is 105 MB; the layers' cached activations and
// gradients come to about 1.5 GB (policy) + 1.7 GB (critic) + 0.8 GB (target, forward only).
// Parameters: 80,834 (policy) + 87,810 (critic), each slab 4x that (values, gradients, Adam moments).
#pragma once
#include <cstdint>
#include <memory>
#include <string>

#include "engine/config/system_config.h"
#include "engine/core/buffer.h"
#include "engine/core/cuda_graph.h"
#include "nn/sac_critic.h"
#include "nn/sac_policy.h"

namespace strehl {

struct SacConfig {
  int state_channels = 10;
  int policy_hidden = 64, policy_layers = 3;  // the authors' hidden_dim, num_layers_actor
  int critic_hidden = 64, critic_layers = 2;  // hidden_dim, num_layers_critic
  double gamma = 0.1, tau = 0.005;
  double actor_lr = 3e-4, critic_lr = 3e-4, alpha_lr = 3e-4;
  double adam_beta1 = 0.9, adam_beta2 = 0.999;
  double initial_alpha = 0.2;
  double entropy_factor = 1.0;
  bool tf32 = false;  // GPU convolutions on TF32 tensor cores
  bool measured_algorithms = false;  // GPU convolutions' cuDNN algorithms chosen by timing them
  bool channels_last = false;        // the networks' activations NHWC (cuDNN's tensor-core layout)
  bool bf16 = false;  // mixed precision: the trunks' activations bfloat16, fp32 weights and heads (channels_last)
  uint32_t seed = 1;  // weights: policy 2 seed, critic 2 seed + 1 (slab initialiser); noise: seed
};

// The agent of the config file's sac section (its networks' size and math, the update's constants),
// seeded with `seed`. Refuses a math the layout cannot run, naming the keys.
SacConfig sac_agent_config(const SacConfigSection& section, uint32_t seed);

// A batch on the agent's device, in the replay ring's layout: states and next_states B x C x G x G,
// actions and rewards B x G x G.
struct SacBatch {
  const float* states = nullptr;
  const float* actions = nullptr;
  const float* rewards = nullptr;
  const float* next_states = nullptr;
  int size = 0;
};

// The last update's losses and alpha, in this order on the device (losses()).
enum SacLossIndex : int { sac_loss_critic = 0, sac_loss_q1, sac_loss_q2, sac_loss_actor, sac_loss_alpha, sac_alpha_value };
constexpr int kSacLossCount = 6;
struct SacLosses {
  float critic, q1, q2, actor, alpha_loss, alpha;  // alpha: exp(log_alpha) after the alpha step
};

class SacAgent {
 public:
  // mask: the G x G 0/1 actuator mask on ctx's device (read once here to count the valid actuators).
  SacAgent(const Context& ctx, const SacConfig& config, int grid_px, const float* mask);

  // state: n x C x G x G -> action (n x G x G, device): the sample (advancing the noise counter), or
  // tanh(mean) x mask when deterministic.
  void act(nn::ConstTensor state, bool deterministic, float* action);
  // The four steps below, in order. With kSacUpdateGraph (env_switch.h) on the GPU, replayed as one
  // CUDA graph from the third update on (same results: the steps only enqueue device work).
  void update(const SacBatch& batch);
  void critic_step(const SacBatch& batch);
  void actor_step(const SacBatch& batch);
  void alpha_step();  // on the log_pi of the last actor_step
  void target_step();

  const float* losses() const { return losses_.data(); }  // kSacLossCount floats, device
  SacLosses read_losses() const;                          // synchronises
  // One safetensors file: policy.*, critic.*, critic_target.*, log_alpha, the Adam moments
  // ({policy,critic,alpha}_optim.exp_avg.* / .exp_avg_sq.*), their step counts and the noise counter.
  void save(const std::string& path);
  // Refuses, naming the tensor and changing nothing, a file with a missing, unknown or differently
  // shaped tensor (another grid or width) or another actuator mask.
  void load(const std::string& path);

  // New optimisers, as torch would make them (changing conditions, sac.change.reset_optimisers): the
  // three Adam optimisers' moments and step counts back to zero (so updates() restarts at 0). The
  // networks, the target, log_alpha and the noise counter are kept.
  void reset_optimisers();

  const SacConfig& config() const { return config_; }
  int grid_px() const { return grid_px_; }
  double target_entropy() const { return target_entropy_; }
  int64_t updates() const { return critic_steps_; }  // since construction, load() or reset_optimisers()
  uint64_t read_noise_step() const;
  nn::GaussianPolicy& policy() { return *policy_; }
  nn::TwinCritic& critic() { return *critic_; }
  nn::TwinCritic& target_critic() { return *target_; }
  nn::ParameterSlab& policy_slab() { return policy_slab_; }
  nn::ParameterSlab& critic_slab() { return critic_slab_; }
  nn::ParameterSlab& target_slab() { return target_slab_; }
  nn::ParameterSlab& alpha_slab() { return alpha_slab_; }
  float* log_alpha() { return alpha_slab_.value(log_alpha_); }

 private:
  nn::PolicyNoise noise() const;
  void check_batch(const SacBatch& batch) const;
  // The steps' device work, no host state changed (the Adam counts advance on the device): what
  // the update's graph captures. The public steps add their host bookkeeping.
  void enqueue_critic_step(const SacBatch& batch);
  void enqueue_actor_step(const SacBatch& batch);
  void enqueue_alpha_step(int batch);
  // Sets the slabs' device Adam counts from the host ones (after load() and reset_optimisers()).
  void sync_adam_steps();
  const Context& ctx_;
  SacConfig config_;
  int grid_px_;
  double target_entropy_ = 0;
  nn::ParameterSlab policy_slab_, critic_slab_, target_slab_, alpha_slab_;
  std::unique_ptr<nn::GaussianPolicy> policy_;
  std::unique_ptr<nn::TwinCritic> critic_, target_;
  int log_alpha_ = -1;
  nn::AdamConfig actor_adam_, critic_adam_, alpha_adam_;
  int64_t actor_steps_ = 0, critic_steps_ = 0, alpha_steps_ = 0;
  Buffer<uint64_t> noise_step_;  // 1
  Buffer<float> losses_;         // kSacLossCount
  nn::TensorStorage td_target_, q1_grad_, q2_grad_, log_prob_grad_, actor_terms_, log_prob_sums_;
  int log_prob_batch_ = 0;  // batch of the last actor_step (0: none since the last alpha_step)
  CudaGraph update_graph_;
};

// The kernels (public: tested on hand-worked values; CUDA device lambdas need named enclosing functions).
// y = r + gamma (min(q1, q2) - exp(*log_alpha) log_prob) for i < count.
void sac_td_target(const Context& ctx, int64_t count, float gamma, const float* reward, const float* q1,
                   const float* q2, const float* log_prob, const float* log_alpha, float* y);
// Per pixel of the actor loss over `count` pixels: terms = (alpha log_prob - min(q1, q2)) / count and
// its gradients (alpha / count; -1 / count into the smaller Q, split in half at a tie, as torch.min).
void sac_actor_terms(const Context& ctx, int64_t count, const float* log_prob, const float* q1, const float* q2,
                     const float* log_alpha, float* terms, float* log_prob_grad, float* q1_grad, float* q2_grad);
// loss = -mean_b(log_alpha (sums[b] + target_entropy)) and d loss / d log_alpha = -mean_b(sums[b] + target_entropy).
void sac_alpha_loss(const Context& ctx, int batch, const float* log_prob_sums, const float* log_alpha,
                    float target_entropy, float* loss, float* log_alpha_grad);
// target = tau online + (1 - tau) target for i < count.
void soft_update(const Context& ctx, int64_t count, double tau, const float* online, float* target);
// losses[sac_loss_critic] = losses[sac_loss_q1] + losses[sac_loss_q2]
void sum_critic_losses(const Context& ctx, float* losses);
// *alpha = exp(*log_alpha)
void exp_log_alpha(const Context& ctx, const float* log_alpha, float* alpha);

}  // namespace strehl
