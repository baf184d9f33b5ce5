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

std::vector<uint32_t> env_seeds(const AoEnv& env, int first, int count) {
  std::vector<uint32_t> seeds;
  for (int a = 0; a < count; ++a) seeds.push_back(env.conditions()[first + a].seed);
  return seeds;
}

}  // namespace

SacTraining::Learners::Learners(const Context& ctx, const SacGrid& grid, const std::vector<uint32_t>& seeds,
                                int64_t capacity, const SacConfigSection& schedule, bool learning, int first, int64_t start)
    : first_env(first),
      start_frame(start),
      state(grid, int(seeds.size())),
      ring(ctx, seeds, capacity, grid.px()),
      delayed(ctx, int(seeds.size()), grid.px()) {
  const int A = int(seeds.size()), C = kSacStateChannels, G = grid.px();
  // GPU only: on the CPU there is nothing to overlap, and each context would hold its own scratch
  // arena (about 1 GB of im2col columns per agent at batch 256 on the paper system). One agent that
  // only acts (evaluation, bench critical-path) stays on the environments' stream: acting through a
  // fork and a join cost the batch-1 path 22-24 us on an H100 (thirty-fourth session).
  if (schedule.agent_streams && (A > 1 || (schedule.overlap_updates && learning)) && ctx.on_gpu()) {
    ctx.synchronize();  // the grid's mask, which each agent reads on its own stream
    for (int a = 0; a < A; ++a) agent_contexts.push_back(std::make_unique<Context>(ctx.device()));
  }
  for (int a = 0; a < A; ++a)
    agents.push_back(std::make_unique<SacAgent>(agent_context(a, ctx), sac_agent_config(schedule, seeds[a]), G, grid.mask()));
  for (const auto& c : agent_contexts) c->synchronize();  // the initial weights, before the first fork
  states = Buffer<float>::zeros(ctx, {A, C, G, G});
  policy_action = Buffer<float>::zeros(ctx, {A, G, G});
  stored_action = Buffer<float>::zeros(ctx, {A, G, G});
}

void SacTraining::Learners::fork(const Context& env) const {
  for (const auto& c : agent_contexts) c->wait_for(env);
}

void SacTraining::Learners::join(const Context& env) const {
  for (const auto& c : agent_contexts) env.wait_for(*c);
}

SacTraining::SacTraining(AoEnv& env, const Calibration& calibration, const TrainedUNet* unet,
                         const SacTrainingSpec& spec)
    : env_(env),
      spec_(spec),
      envs_(env.envs()),
      agents_count_(spec.agents),
      grid_px_(calibration.vdm.size),
      command_size_(int(calibration.valid_actuators.size()) + 2),
      integrator_(env.context(), env.config().control, calibration.command, calibration.basis,
                  int(calibration.valid_actuators.size()), env.envs()),
      grid_(env.context(), calibration),
      reward_(grid_, env.envs(), SacRewardConfig{spec.schedule.reward_scale, spec.schedule.penalty_weight, 1600}),
      action_map_(env.context(), calibration, spec.schedule.freedom_v, spec.agents, &integrator_.filter_matrix()) {
  const Context& ctx = env.context();
  const int A = spec.agents, E = env.envs(), G = grid_px_, n = int(calibration.valid_actuators.size());
  STREHL_REQUIRE(A >= 1 && E == spec.envs(), "SAC training: ", E, " environments for ", A, " agents",
                 spec.baseline ? ", their baselines" : "", spec.scratch() ? ", the scratch agents" : "", " (expected ",
                 spec.envs(), ")");
  const SacChangeConfig& change = spec.schedule.change;
  const std::string change_problem = change.problem(env.atmosphere().layers());
  STREHL_REQUIRE(change_problem.empty(), "SAC training: ", change_problem);
  STREHL_REQUIRE(!change.active() || change.frame < spec.schedule.frames, "SAC training: sac.change.frame = ",
                 change.frame, " must be below the run's frames (sac.frames or --frames = ", spec.schedule.frames,
                 "), or the conditions never change");
  if (change.active()) change_frame_ = change.frame;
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
  const int64_t capacity = spec.evaluate ? 1 : spec.schedule.replay;
  learners_ = std::make_unique<Learners>(ctx, grid_, env_seeds(env, 0, A), capacity, spec.schedule, !spec.evaluate, 0, 0);
  if (spec.scratch())
    scratch_ = std::make_unique<Learners>(ctx, grid_, env_seeds(env, spec.scratch_env(0), A), capacity, spec.schedule,
                                          true, spec.scratch_env(0), change_frame_);
  const int C = kSacStateChannels, B = spec.schedule.batch;
  reward_map_ = Buffer<float>::zeros(ctx, {E, G, G});
  reward_means_ = Buffer<float>::zeros(ctx, {E, kSacRewardTerms});
  // the baseline rows (and scratch rows before the change) stay zero
  increment_ = Buffer<float>::zeros(ctx, {E, n + 2});
  filtered_increment_ = Buffer<float>::zeros(ctx, {E, n + 2});
  action_values_ = Buffer<float>::zeros(ctx, {E, n});
  batch_states_ = Buffer<float>(ctx, {A, B, C, G, G});
  batch_next_ = Buffer<float>(ctx, {A, B, C, G, G});
  batch_actions_ = Buffer<float>(ctx, {A, B, G, G});
  batch_rewards_ = Buffer<float>(ctx, {A, B, G, G});
  reward_sums_ = Buffer<float>::zeros(ctx, {E, kSacRewardTerms});
  command_sums_ = Buffer<float>::zeros(ctx, {E, kCommandStatistics});
  loss_sums_ = Buffer<float>::zeros(ctx, {A * (scratch_ ? 2 : 1), kSacLossCount});
  timer_ = std::make_unique<DeviceTimer>(ctx);
}

bool SacTraining::sampling(const Learners& l) const {
  if (spec_.evaluate || !acting(l)) return false;
  return (change_frame_ > 0 && spec_.schedule.change.explore_always) || frame_ - l.start_frame < spec_.schedule.explore_frames;
}

bool SacTraining::updating(const Learners& l) const {
  return !spec_.evaluate && acting(l) && l.ring.size() > spec_.schedule.batch &&
         frame_ - l.start_frame < spec_.schedule.update_frames;
}

bool SacTraining::exploring() const { return sampling(*learners_); }
bool SacTraining::scratch_exploring() const { return scratch_ && sampling(*scratch_); }

void SacTraining::resume_at(int64_t frame) {
  STREHL_REQUIRE(frame_ == 0 && frame >= 0, "SAC training: resume_at(", frame, ") after ", frame_, " frames");
  STREHL_REQUIRE(frame < spec_.schedule.frames, "SAC training: resuming at frame ", frame, " leaves nothing of the run's ",
                 spec_.schedule.frames, " frames");
  if (change_frame_ > 0 && frame > change_frame_) {
    env_.skip_frames(change_frame_);
    change_conditions();
    env_.skip_frames(frame - change_frame_);
  } else {
    env_.skip_frames(frame);  // (resuming at the change frame itself: step() applies it)
  }
  frame_ = frame;
}

void SacTraining::apply_change() {
  change_conditions();
  if (spec_.evaluate) return;
  reset_replay();
  if (spec_.schedule.change.reset_optimisers)
    for (auto& agent : learners_->agents) agent->reset_optimisers();
}

void SacTraining::change_conditions() {
  const SacChangeConfig& change = spec_.schedule.change;
  Atmosphere& atmosphere = env_.atmosphere();
  if (change.kind == "r0") {
    atmosphere.set_r0(change.r0_m);  // every environment, also one of another r0 before
  } else {
    std::vector<double> speeds, directions;
    for (int l = 0; l < atmosphere.layers(); ++l) {
      speeds.push_back(change.kind == "wind_speed" ? change.wind_speeds_mps[l] : atmosphere.wind_speed_mps(l));
      directions.push_back(atmosphere.wind_direction_deg(l) +
                           (change.kind == "wind_direction" ? change.wind_direction_offset_deg : 0.0));
    }
    atmosphere.set_wind(speeds, directions);
  }
}

void SacTraining::step() {
  NvtxRange frame_range("sac frame");
  step_environment();
  control();
  learn();
}

void SacTraining::step_environment() {
  if (change_frame_ > 0 && frame_ == change_frame_) {
    NvtxRange r("change conditions");
    apply_change();
  }
  NvtxRange r("env step");
  env_.step(integrator_.hddm_commands(), integrator_.tt_commands());
}

void SacTraining::control() {
  const int A = agents_count_, G = grid_px_, C = kSacStateChannels;
  const int64_t plane = int64_t(G) * G;
  const std::array<Learners*, 2> sets = learner_sets();
  {
    NvtxRange r("reconstruct");
    if (unet_)  // the U-Net beside the linear product (integrator.h)
      integrator_.reconstruct(env_.wfs().measurement(), *unet_, env_.wfs().noisy_image());
    else
      integrator_.reconstruct(env_.wfs().measurement());
    for (Learners* l : sets)
      if (l && acting(*l)) l->state.build(integrator_.z() + int64_t(l->first_env) * command_size_, l->states.data());
    integrator_.prefilter();  // F(C_{k-1} + z_k), beside the policy
  }
  {
    NvtxRange r("act");
    // one set of agents acting on every environment (no baselines, no scratch agents: the deployed controller's path)
    const bool one_set = !scratch_ && A == envs_ && acting(*learners_);
    finish_updates();  // the agents act with the policies of the last updates
    for (Learners* l : sets) {
      if (!l || !acting(*l)) continue;  // a scratch env before the change: the integrator alone
      const bool deterministic = !sampling(*l);
      l->fork(env_.context());
      for (int a = 0; a < A; ++a)
        l->agents[a]->act({l->states.data() + a * C * plane, {1, C, G, G}}, deterministic, l->policy_action.data() + a * plane);
      l->join(env_.context());
      // F da(a_k) by one product from the map (da itself and the replay's a_f wait for learn(): off the critical path);
      // where the agents act on every environment, the product's sums go into the delay line as they come
      if (!one_set)
        action_map_.filtered_increment(l->policy_action.data(), filtered_increment_.data() + int64_t(l->first_env) * command_size_);
    }
    if (one_set)
      integrator_.integrate_prefiltered_product(action_map_.filtered_increment_matrix(), action_map_.grid_cells(),
                                                learners_->policy_action.data());
    else
      integrator_.integrate_prefiltered(filtered_increment_.data());
  }
}

void SacTraining::learn() {
  const int A = agents_count_, G = grid_px_, C = kSacStateChannels, B = spec_.schedule.batch;
  const int64_t plane = int64_t(G) * G;
  const std::array<Learners*, 2> sets = learner_sets();
  {
    NvtxRange r("reward and store");
    for (Learners* l : sets) {  // this frame's da and (learning) a_f from the actions control() took
      if (!l || !acting(*l)) continue;
      float* values = action_values_.data() + int64_t(l->first_env) * (command_size_ - 2);
      action_map_.gather(l->policy_action.data(), values);
      action_map_.increment(values, increment_.data() + int64_t(l->first_env) * command_size_);
      if (!spec_.evaluate) action_map_.store(values, l->stored_action.data());  // (evaluation stores nothing)
    }
    reward_.compute(integrator_.z(), integrator_.command(), reward_map_.data(), reward_means_.data());
    add_command_statistics(env_.context(), envs_, command_size_ - 2, env_.config().control.clip_v, increment_.data(),
                           integrator_.command(), command_sums_.data());
    // The scratch envs' history runs from frame 0, so their first state after the change is whole.
    for (Learners* l : sets)
      if (l) l->state.push(integrator_.command() + int64_t(l->first_env) * command_size_);
    accumulate_window();
    for (Learners* l : sets)
      if (l && acting(*l) && !spec_.evaluate)
        l->delayed.step(l->ring, l->states.data(), l->stored_action.data(), reward_map_.data() + l->first_env * plane);
  }
  ++window_frames_;
  if (!spec_.evaluate) {
    NvtxRange r("sac updates");
    const bool timed = frame_ % 50 == 0;  // a few timed frames: timing synchronises
    const bool scratch_updating = sets[1] && updating(*sets[1]);
    bool started = false;
    for (int set = 0; set < 2; ++set) {
      Learners* l = sets[set];
      if (!l || !updating(*l)) continue;
      if (timed && !started) timer_->start();
      started = true;
      l->ring.sample(B, uint64_t(frame_), batch_states_.data(), batch_actions_.data(), batch_rewards_.data(),
                     batch_next_.data());
      l->fork(env_.context());
      for (int a = 0; a < A; ++a) {
        l->agents[a]->update({batch_states_.data() + int64_t(a) * B * C * plane, batch_actions_.data() + int64_t(a) * B * plane,
                              batch_rewards_.data() + int64_t(a) * B * plane, batch_next_.data() + int64_t(a) * B * C * plane,
                              B});
        // on the agent's own stream: each agent its own row of the sums
        sac_add_into(l->agent_context(a, env_.context()), l->agents[a]->losses(), kSacLossCount,
                     loss_sums_.data() + (set * A + a) * kSacLossCount);
      }
      // The sets share the batch buffers, so a set's updates end before the next set samples. The
      // frame's last updates may run on beside the next frame's env step: sampling again comes after
      // the next act, which waits for them (finish_updates). Timed frames join: the timer stops after.
      const bool run_on = spec_.schedule.overlap_updates && !timed && !(set == 0 && scratch_updating);
      if (run_on)
        updates_pending_ = true;
      else
        l->join(env_.context());
      ++(set == 0 ? window_updates_ : window_scratch_updates_);
    }
    if (timed && started) {
      timed_ms_ += timer_->stop_ms();
      ++timed_;
    }
  }
  ++frame_;
}

void SacTraining::accumulate_window() {
  sac_add_into(env_.context(), reward_means_.data(), int64_t(envs_) * kSacRewardTerms, reward_sums_.data());
}

void SacTraining::finish_updates() {
  if (!updates_pending_) return;
  for (Learners* l : learner_sets())
    if (l) l->join(env_.context());
  updates_pending_ = false;
}

SacWindow SacTraining::window() {
  finish_updates();  // the loss sums are written on the agents' streams
  SacWindow w;
  w.frames = window_frames_;
  w.updates = window_updates_;
  w.scratch_updates = window_scratch_updates_;
  const std::vector<float> rewards = reward_sums_.download(), losses = loss_sums_.download();
  const std::vector<float> commands = command_sums_.download();
  for (int e = 0; e < envs_; ++e) {
    std::array<double, kSacRewardTerms> r{};
    for (int t = 0; t < kSacRewardTerms; ++t) r[t] = rewards[e * kSacRewardTerms + t] / std::max<int64_t>(w.frames, 1);
    w.reward.push_back(r);
    w.commands.push_back(command_statistics(commands.data() + e * kCommandStatistics, command_size_ - 2, w.frames));
  }
  for (int set = 0; set < (scratch_ ? 2 : 1); ++set)
    for (int a = 0; a < agents_count_; ++a) {
      const float* l = losses.data() + (set * agents_count_ + a) * kSacLossCount;
      const float k = float(std::max<int64_t>(set == 0 ? w.updates : w.scratch_updates, 1));
      (set == 0 ? w.losses : w.scratch_losses)
          .push_back({l[sac_loss_critic] / k, l[sac_loss_q1] / k, l[sac_loss_q2] / k, l[sac_loss_actor] / k,
                      l[sac_loss_alpha] / k, l[sac_alpha_value] / k});
    }
  w.update_ms = timed_ ? timed_ms_ / timed_ : 0;
  reward_sums_.fill_zero();
  command_sums_.fill_zero();
  loss_sums_.fill_zero();
  window_frames_ = window_updates_ = window_scratch_updates_ = timed_ = 0;
  timed_ms_ = 0;
  return w;
}

void SacTraining::reset_replay() {
  for (Learners* l : learner_sets()) {
    if (!l) continue;
    l->ring.reset();
    l->delayed.reset();
  }
}

}  // namespace strehl
