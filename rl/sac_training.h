// The SAC training loop over a batched AoEnv (SPEC.md section 5; paper_code.md section 5, "Frame
// order"): A independent agents (own networks, optimisers, replay ring and environment seed) and,
// optionally, A baseline environments on the same seeds that run the integrator alone, all stepped
// as one batch on one device. One frame, per environment, all on the device:
//   1. the environment steps on the commands the delay line holds (WFS exposure, science Strehl);
//   2. z_k = the integrator's reconstruction (linear, and the U-Net's when the controller uses it);
//   3. s_k = state(command history, z_k); a_k = policy(s_k), sampled before explore_frames, then
//      the mean action;
//   4. C_k = clip(F(C_{k-1} + z_k) + F da(a_k)) (baseline environments: da = 0), into the delay line: F(C_{k-1} + z_k)
//      beside the policy, F da by one product after it (Integrator::integrate_prefiltered);
//   5. r_k = reward(z_k, C_k) for every environment (the baseline's is logged, not learnt from);
//   6. the replay ring receives (s_{k-2}, a_{k-2}, r_k, s_k) per agent; the history takes C_k;
//   7. once the ring holds more than a batch (and before update_frames), each agent updates once
//      on a batch sampled from its own ring.
// Nothing is read back to the host inside a frame; window() reads the per-window sums.
//
// Changing conditions (experiment 7, schedule.change): at the start of frame change.frame (after
// change.frame frames in the old conditions) every environment gets the new wind or r0, and the
// agents' replay rings (and, with reset_optimisers, their Adam moments) are emptied. With
// change.scratch, A scratch agents (fresh networks, optimisers and ring; weights and noise from their
// env seed, as the agents') run on A more environments of the agents' seeds: the plain integrator
// until the change, then the agent's correction, exploring and updating on their own schedule
// counted from the change. With change.explore_always every agent samples its actions all run long.
// Environment layout, A agents: [agents 0..A-1 | baselines A..2A-1 (spec.baseline) | scratch (last A)].
// Without a change configured, a run is bit for bit what it was before the change existed.
#pragma once
#include <array>
#include <memory>
#include <string>
#include <vector>

#include "engine/ao_env.h"
#include "engine/control/integrator.h"
#include "engine/core/timer.h"
#include "rl/command_statistics.h"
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
  SacConfigSection schedule;  // frames, exploration, updates, batch, replay, SAC hyperparameters, change

  // Scratch agents: a change is configured with change.scratch and the agents train (evaluation
  // applies the change to the environments but has no scratch agents).
  bool scratch() const { return schedule.change.active() && schedule.change.scratch && !evaluate; }
  int envs() const { return agents * (1 + (baseline ? 1 : 0) + (scratch() ? 1 : 0)); }
  int baseline_env(int a) const { return agents + a; }
  int scratch_env(int a) const { return envs() - agents + a; }
};

// Means over one logging window.
struct SacWindow {
  int64_t frames = 0, updates = 0;                // frames in the window, updates per agent
  std::vector<std::array<double, kSacRewardTerms>> reward;  // per environment: total, hddm, tt, penalty
  std::vector<CommandStatistics> commands;        // per environment: the action's RMS, the clipped commands
  std::vector<SacLosses> losses;                  // per agent, mean over the window's updates
  int64_t scratch_updates = 0;                    // updates per scratch agent
  std::vector<SacLosses> scratch_losses;          // per scratch agent (none without scratch agents)
  double update_ms = 0;                           // one frame's updates (all agents), sampled
};

class SacTraining {
 public:
  // env: spec.envs() environments in the layout above, agent a on env a; its mirrors already select
  // the calibration's valid actuators. unet: the trained U-Net when control.controller uses it.
  SacTraining(AoEnv& env, const Calibration& calibration, const TrainedUNet* unet, const SacTrainingSpec& spec);

  // One frame of every environment (and one update per agent when due); the change of conditions
  // first when this is frame change.frame. step() = step_environment(); control(); learn().
  void step();
  // The three parts of a frame, public so that a benchmark can time control() alone: the critical
  // path of a real loop (camera image in, command out: U-Net and linear reconstruction, state,
  // policy, action map, integration, delay line). It enqueues device work only (no host sync, no
  // host state change but finish_updates' flag; none in evaluation), so it can be captured as a CUDA graph. learn() is the rest: reward,
  // command history, replay store, updates, and the frame count.
  void step_environment();
  void control();
  void learn();
  int64_t frame() const { return frame_; }
  // Before the first step(): go on from frame `frame` of a run whose agents (and, past the change,
  // scratch agents) the caller has loaded. The frame count, and with it the schedule (exploration,
  // updates, the change, replay sampling), goes on from there; the environments skip that many frames,
  // so the turbulence and the WFS noise are the uninterrupted run's (the change applied at its frame).
  // The caller restores the rest: the loop's commands and histories (load_loop_state) and the replay
  // rings (rl/replay_checkpoint.h). Without them the loop closes again from flat mirrors, and empty
  // rings fill again while the updates wait for a batch.
  void resume_at(int64_t frame);
  // The window since the last call (synchronises; resets the sums).
  SacWindow window();
  // The environments' stream waits for the agents' updates still running (sac.overlap_updates: a
  // frame's updates run on beside the next frame's env step). Before reading anything of the agents
  // through the environments' context; control() and window() call it. Enqueues a wait only.
  void finish_updates();
  // Whether the next step() samples the agents' (the scratch agents') actions.
  bool exploring() const;
  bool scratch_exploring() const;
  // Whether the next step() runs in the changed conditions (false without a change).
  bool changed() const { return change_frame_ > 0 && frame_ >= change_frame_; }
  int64_t change_frame() const { return change_frame_; }  // 0: no change

  SacAgent& agent(int a) { return *learners_->agents[a]; }
  int agents() const { return int(learners_->agents.size()); }
  SacAgent& scratch_agent(int a) { return *scratch_->agents[a]; }
  int scratch_agents() const { return scratch_ ? int(scratch_->agents.size()) : 0; }
  int64_t replay_size() const { return learners_->ring.size(); }  // transitions per agent
  ReplayRing& replay() { return learners_->ring; }                  // the agents' rings, env-major
  ReplayRing* scratch_replay() { return scratch_ ? &scratch_->ring : nullptr; }
  int64_t scratch_replay_size() const { return scratch_ ? scratch_->ring.size() : 0; }
  Integrator& integrator() { return integrator_; }
  const SacTrainingSpec& spec() const { return spec_; }
  // Empties every agent's replay ring (the scratch agents' too) and forgets the held transitions.
  void reset_replay();
  // The loop's state beside the agents' checkpoints (rl/sac_loop_state.cpp): the integrator's
  // commands and delay line, and per set of agents the state history and the held transitions, in
  // one safetensors file. With it (and the replay rings, rl/replay_checkpoint.h) a resumed run goes
  // on bit for bit as the uninterrupted one. load_loop_state() checks every tensor before it writes
  // any, and refuses a file of another system, naming the tensor.
  void save_loop_state(const std::string& path);
  void load_loop_state(const std::string& path);

  // The window sums (public: CUDA device lambdas need functions with external linkage).
  void accumulate_window();

 private:
  // A agents on A consecutive environments from first_env, each with its own networks and replay
  // ring, acting and learning from start_frame on (their explore and update frames count from there).
  // learning: false in evaluation (they act only).
  struct Learners {
    Learners(const Context& ctx, const SacGrid& grid, const std::vector<uint32_t>& seeds, int64_t capacity,
             const SacConfigSection& schedule, bool learning, int first_env, int64_t start_frame);
    int first_env;
    int64_t start_frame;
    SacState state;
    ReplayRing ring;
    DelayedTransition delayed;
    // sac.agent_streams with several agents (or sac.overlap_updates, learning) on the GPU: one context per
    // agent (its own stream, library handles and scratch), on which it acts and updates between a
    // fork from the environments' stream and a join back; empty otherwise (the agents use the
    // environments' context). Declared before the agents: it outlives them.
    std::vector<std::unique_ptr<Context>> agent_contexts;
    std::vector<std::unique_ptr<SacAgent>> agents;
    Buffer<float> states, policy_action, stored_action;  // A x C x G x G, A x G x G, A x G x G
    void fork(const Context& env) const;  // the agents' streams wait for the environments'
    void join(const Context& env) const;  // the environments' stream waits for every agent's
    const Context& agent_context(int a, const Context& env) const { return agent_contexts.empty() ? env : *agent_contexts[a]; }
  };
  bool acting(const Learners& learners) const { return frame_ >= learners.start_frame; }
  std::vector<CarriedState> carried_state();  // the integrator's, then each set's (save_loop_state)
  bool sampling(const Learners& learners) const;
  bool updating(const Learners& learners) const;
  void apply_change();
  void change_conditions();  // the new wind or r0 in every environment (apply_change's first part)

  AoEnv& env_;
  SacTrainingSpec spec_;
  int envs_, agents_count_, grid_px_, command_size_;  // command_size_: n + 2 volts per env
  int64_t frame_ = 0, window_updates_ = 0, window_scratch_updates_ = 0, window_frames_ = 0, timed_ = 0;
  int64_t change_frame_ = 0;
  bool updates_pending_ = false;  // the last updates not yet joined (finish_updates)
  double timed_ms_ = 0;
  Integrator integrator_;
  std::unique_ptr<UNetReconstructor> unet_;
  SacGrid grid_;
  SacReward reward_;
  SacActionMap action_map_;
  std::unique_ptr<Learners> learners_, scratch_;  // scratch_: null without scratch agents
  // The agents, then the scratch agents (null without them): the order of every per-set loop and file.
  std::array<Learners*, 2> learner_sets() const { return {learners_.get(), scratch_.get()}; }
  Buffer<float> reward_map_, reward_means_, increment_;  // increment_: da, envs x (n + 2)
  Buffer<float> filtered_increment_, action_values_;      // F da, envs x (n + 2); the actions at the actuators, envs x n
  Buffer<float> batch_states_, batch_actions_, batch_rewards_, batch_next_;  // shared by both sets, in turn
  Buffer<float> reward_sums_, loss_sums_;  // envs x 4, (agents, then scratch agents) x kSacLossCount
  Buffer<float> command_sums_;              // envs x kCommandStatistics (rl/command_statistics.h)
  std::unique_ptr<DeviceTimer> timer_;     // made once: the frame allocates nothing
};

}  // namespace strehl
