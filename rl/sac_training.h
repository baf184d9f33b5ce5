// The SAC training loop over a batched AoEnv (SPEC.md section 5; paper_code.md section 5, "Frame
// order"): A independent agents (own networks, optimisers, replay ring and environment seed) and,
// optionally, A baseline environments on the same seeds that run the integrator alone, all stepped
// as one batch on one device. One frame, per environment, all on the device:
//   1. the environment steps on the commands the delay line holds (WFS exposure, science Strehl);
//   2. z_k = the integrator's reconstruction (linear, and the U-Net's when the controller uses it);
//   3. s_k = state(command history, z_k); a_k = policy(s_k), sampled before explore_frames, then
//      the mean action;
//   4. C_k = clip(F(C_{k-1} + z_k + da(a_k))) (baseline environments: da = 0), into the delay line;
//   5. r_k = reward(z_k, C_k) for every environment (the baseline's is logged, not learnt from);
//   6. the replay ring receives (s_{k-2}, a_{k-2}, r_k, s_k) per agent; the history takes C_k;
//   7. once the ring holds more than a batch (and before update_frames), each agent updates once
//      on a batch sampled from its own ring.
// Nothing is read back to the host inside a frame; window() reads the per-window sums.
#pragma once
#include <array>
#include <memory>
#include <string>
#include <vector>

#include "engine/ao_env.h"
#include "engine/control/integrator.h"
#include "engine/core/timer.h"
#include "rl/delayed_transition.h"
#include "rl/replay_ring.h"
#include "rl/sac_action.h"
#include "rl/sac_agent.h"
#include "rl/sac_reward.h"
#include "rl/sac_state.h"
#include "rl/unet_reconstructor.h"

namespace strehl {

struct SacTrainingSpec {
  int agents = 1;
  bool baseline = false;    // A more environments: env A + a is agent a's baseline (same seed)
  bool evaluate = false;    // deterministic actions, no replay, no updates (a trained policy)
  SacConfigSection schedule;  // frames, exploration, updates, batch, replay, SAC hyperparameters
};

// Means over one logging window.
struct SacWindow {
  int64_t frames = 0, updates = 0;                // frames in the window, updates per agent
  std::vector<std::array<double, kSacRewardTerms>> reward;  // per environment: total, hddm, tt, penalty
  std::vector<SacLosses> losses;                  // per agent, mean over the window's updates
  double update_ms = 0;                           // one frame's updates (all agents), sampled
};

class SacTraining {
 public:
  // env: agents (x2 with the baseline) environments, agent a on env a; its mirrors already select
  // the calibration's valid actuators. unet: the trained U-Net when control.controller uses it.
  SacTraining(AoEnv& env, const Calibration& calibration, const TrainedUNet* unet, const SacTrainingSpec& spec);

  void step();  // one frame of every environment (and one update per agent when due)
  int64_t frame() const { return frame_; }
  // The window since the last call (synchronises; resets the sums).
  SacWindow window();
  bool exploring() const { return !spec_.evaluate && frame_ < spec_.schedule.explore_frames; }

  SacAgent& agent(int a) { return *agents_[a]; }
  int agents() const { return int(agents_.size()); }
  Integrator& integrator() { return integrator_; }
  const SacTrainingSpec& spec() const { return spec_; }
  // Empties every agent's replay ring (changing conditions, experiment 7).
  void reset_replay();

  // The window sums (public: CUDA device lambdas need functions with external linkage).
  void accumulate_window();

 private:
  AoEnv& env_;
  SacTrainingSpec spec_;
  int envs_, agents_count_, grid_px_;
  int64_t frame_ = 0, window_updates_ = 0, window_frames_ = 0, timed_ = 0;
  double timed_ms_ = 0;
  Integrator integrator_;
  std::unique_ptr<UNetReconstructor> unet_;
  SacGrid grid_;
  SacState state_;
  SacReward reward_;
  SacActionMap action_map_;
  ReplayRing ring_;
  DelayedTransition delayed_;
  std::vector<std::unique_ptr<SacAgent>> agents_;
  Buffer<float> states_, policy_action_, stored_action_, reward_map_, reward_means_, increment_;
  Buffer<float> batch_states_, batch_actions_, batch_rewards_, batch_next_;
  Buffer<float> reward_sums_, loss_sums_;  // envs x 4, agents x kSacLossCount
  std::unique_ptr<DeviceTimer> timer_;     // made once: the frame allocates nothing
};

}  // namespace strehl
