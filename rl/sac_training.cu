#include "rl/sac_training.h"

#include <cmath>

#include "engine/core/nvtx_range.h"
#include "engine/core/timer.h"
#include "kernels/launch.h"

namespace strehl {

// dst[i] += src[i] for i < n (the window sums stay on the device).
void sac_add_into(const Context& ctx, const float* src, int64_t n, float* dst) {
  for_each(ctx, n, [=] STREHL_HD(int64_t i) { dst[i] += src[i]; });
}

namespace {

SacConfig agent_config(const SacConfigSection& s, uint32_t seed) {
  SacConfig c;
  c.policy_hidden = c.critic_hidden = s.hidden;
  c.gamma = s.gamma;
  c.tau = s.tau;
  c.actor_lr = c.critic_lr = c.alpha_lr = s.learning_rate;
  c.initial_alpha = s.initial_alpha;
  c.tf32 = s.math == "tf32";
  c.seed = seed;
  return c;
}

std::vector<uint32_t> agent_seeds(const AoEnv& env, int agents) {
  std::vector<uint32_t> seeds;
  for (int a = 0; a < agents; ++a) seeds.push_back(env.conditions()[a].seed);
  return seeds;
}

}  // namespace

SacTraining::SacTraining(AoEnv& env, const Calibration& calibration, const TrainedUNet* unet,
                         const SacTrainingSpec& spec)
    : env_(env),
      spec_(spec),
      envs_(env.envs()),
      agents_count_(spec.agents),
      grid_px_(calibration.vdm.size),
      integrator_(env.context(), env.config().control, calibration.command, calibration.basis,
                  int(calibration.valid_actuators.size()), env.envs()),
      grid_(env.context(), calibration),
      state_(grid_, spec.agents),
      reward_(grid_, env.envs(), SacRewardConfig{spec.schedule.reward_scale, spec.schedule.penalty_weight, 1600}),
      action_map_(env.context(), calibration, spec.schedule.freedom_v, spec.agents),
      ring_(env.context(), agent_seeds(env, spec.agents), spec.evaluate ? 1 : spec.schedule.replay, calibration.vdm.size),
      delayed_(env.context(), spec.agents, calibration.vdm.size) {
  const Context& ctx = env.context();
  const int A = spec.agents, E = env.envs(), G = grid_px_, n = int(calibration.valid_actuators.size());
  STREHL_REQUIRE(A >= 1 && E == A * (spec.baseline ? 2 : 1), "SAC training: ", E, " environments for ", A,
                 " agents", spec.baseline ? " and their baselines" : "", " (expected ", A * (spec.baseline ? 2 : 1), ")");
  STREHL_REQUIRE(env.config().control.delay_frames >= 1, "SAC training needs control.delay_frames >= 1 (got ",
                 env.config().control.delay_frames, ")");
  const std::string& controller = env.config().control.controller;
  STREHL_REQUIRE(controller == "linear" || controller == "unet" || controller == "unet+linear", "SAC training: control.controller '",
                 controller, "' must be linear, unet or unet+linear (the reconstruction z the agent sees)");
  integrator_.set_linear_enabled(controller != "unet");
  if (controller != "linear") {
    STREHL_REQUIRE(unet, "SAC training: control.controller '", controller, "' needs a trained U-Net (control.unet)");
    unet_ = std::make_unique<UNetReconstructor>(ctx, calibration, env.wfs(), *unet, E);
  }
  for (int a = 0; a < A; ++a)
    agents_.push_back(std::make_unique<SacAgent>(ctx, agent_config(spec.schedule, env.conditions()[a].seed), G, grid_.mask()));
  const int C = kSacStateChannels, B = spec.schedule.batch;
  states_ = Buffer<float>::zeros(ctx, {A, C, G, G});
  policy_action_ = Buffer<float>::zeros(ctx, {A, G, G});
  stored_action_ = Buffer<float>::zeros(ctx, {A, G, G});
  reward_map_ = Buffer<float>::zeros(ctx, {E, G, G});
  reward_means_ = Buffer<float>::zeros(ctx, {E, kSacRewardTerms});
  increment_ = Buffer<float>::zeros(ctx, {E, n + 2});  // the baseline rows stay zero
  batch_states_ = Buffer<float>(ctx, {A, B, C, G, G});
  batch_next_ = Buffer<float>(ctx, {A, B, C, G, G});
  batch_actions_ = Buffer<float>(ctx, {A, B, G, G});
  batch_rewards_ = Buffer<float>(ctx, {A, B, G, G});
  reward_sums_ = Buffer<float>::zeros(ctx, {E, kSacRewardTerms});
  loss_sums_ = Buffer<float>::zeros(ctx, {A, kSacLossCount});
  timer_ = std::make_unique<DeviceTimer>(ctx);
}

void SacTraining::step() {
  const int A = agents_count_, G = grid_px_, C = kSacStateChannels, B = spec_.schedule.batch;
  const int64_t plane = int64_t(G) * G;
  NvtxRange frame_range("sac frame");
  {
    NvtxRange r("env step");
    env_.step(integrator_.hddm_commands(), integrator_.tt_commands());
  }
  {
    NvtxRange r("reconstruct");
    const float* c_nl = unet_ ? unet_->correction(env_.wfs().noisy_image()) : nullptr;
    integrator_.reconstruct(env_.wfs().measurement(), c_nl);
    state_.build(integrator_.z(), states_.data());  // the agents' envs come first
  }
  {
    NvtxRange r("act");
    const bool deterministic = spec_.evaluate || frame_ >= spec_.schedule.explore_frames;
    for (int a = 0; a < A; ++a)
      agents_[a]->act({states_.data() + a * C * plane, {1, C, G, G}}, deterministic, policy_action_.data() + a * plane);
    action_map_.apply(policy_action_.data(), stored_action_.data(), increment_.data());
    integrator_.integrate(increment_.data());
  }
  {
    NvtxRange r("reward and store");
    reward_.compute(integrator_.z(), integrator_.command(), reward_map_.data(), reward_means_.data());
    state_.push(integrator_.command());
    accumulate_window();
    if (!spec_.evaluate) delayed_.step(ring_, states_.data(), stored_action_.data(), reward_map_.data());
  }
  ++window_frames_;
  if (!spec_.evaluate) {
    NvtxRange r("sac updates");
    if (ring_.size() > B && frame_ < spec_.schedule.update_frames) {
      const bool timed = frame_ % 50 == 0;  // a few timed frames: timing synchronises
      if (timed) timer_->start();
      ring_.sample(B, uint64_t(frame_), batch_states_.data(), batch_actions_.data(), batch_rewards_.data(),
                   batch_next_.data());
      for (int a = 0; a < A; ++a) {
        agents_[a]->update({batch_states_.data() + int64_t(a) * B * C * plane, batch_actions_.data() + int64_t(a) * B * plane,
                            batch_rewards_.data() + int64_t(a) * B * plane, batch_next_.data() + int64_t(a) * B * C * plane,
                            B});
        sac_add_into(env_.context(), agents_[a]->losses(), kSacLossCount, loss_sums_.data() + a * kSacLossCount);
      }
      if (timed) {
        timed_ms_ += timer_->stop_ms();
        ++timed_;
      }
      ++window_updates_;
    }
  }
  ++frame_;
}

void SacTraining::accumulate_window() {
  sac_add_into(env_.context(), reward_means_.data(), int64_t(envs_) * kSacRewardTerms, reward_sums_.data());
}

SacWindow SacTraining::window() {
  SacWindow w;
  w.frames = window_frames_;
  w.updates = window_updates_;
  const std::vector<float> rewards = reward_sums_.download(), losses = loss_sums_.download();
  for (int e = 0; e < envs_; ++e) {
    std::array<double, kSacRewardTerms> r{};
    for (int t = 0; t < kSacRewardTerms; ++t) r[t] = rewards[e * kSacRewardTerms + t] / std::max<int64_t>(w.frames, 1);
    w.reward.push_back(r);
  }
  for (int a = 0; a < agents_count_; ++a) {
    const float* l = losses.data() + a * kSacLossCount;
    const float k = float(std::max<int64_t>(w.updates, 1));
    w.losses.push_back({l[sac_loss_critic] / k, l[sac_loss_q1] / k, l[sac_loss_q2] / k, l[sac_loss_actor] / k,
                        l[sac_loss_alpha] / k, l[sac_alpha_value] / k});
  }
  w.update_ms = timed_ ? timed_ms_ / timed_ : 0;
  reward_sums_.fill_zero();
  loss_sums_.fill_zero();
  window_frames_ = window_updates_ = timed_ = 0;
  timed_ms_ = 0;
  return w;
}

void SacTraining::reset_replay() {
  ring_.reset();
  delayed_.reset();
}

}  // namespace strehl
