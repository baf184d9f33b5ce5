// Delayed credit assignment (paper_code.md section 5, utils.DelayedMDP with delay 1): the reward r_k
// of frame k is computed from the reconstruction in s_k, and s_k comes from the WFS exposure that saw
// the command holding a_{k-2}. So the transition stored at frame k is (s_{k-2}, a_{k-2}, r_k, s_k):
// action and reward are two frames apart, and the "next state" is two frames after the action's.
// This keeps the last two (state, action) pairs of every env on the device (two slots shifted by
// device copies, no moving head, so a captured graph replays it unchanged once both are held).
#pragma once
#include <cstdint>

#include "engine/core/buffer.h"
#include "engine/core/carried_state.h"
#include "rl/replay_ring.h"

namespace strehl {

constexpr int kSacDelayFrames = 2;

class DelayedTransition {
 public:
  DelayedTransition(const Context& ctx, int envs, int grid_px, int state_channels = kSacStateChannels);

  // Frame k, with s_k (envs x C x G x G), a_k and r_k (envs x G x G), all on the device: once two
  // earlier frames are held, pushes (s_{k-2}, a_{k-2}, r_k, s_k) into ring (before keeping frame k,
  // as the authors' loop does); then keeps (s_k, a_k). Returns whether a transition was pushed:
  // false at the first two frames after construction or reset().
  bool step(ReplayRing& ring, const float* state, const float* action, const float* reward);
  // Forgets the held pairs (a new episode): pushes restart two frames later.
  void reset() { held_ = 0; }
  int held() const { return held_; }  // 0, 1 or 2 frames
  // The held pairs as checkpoint arrays, and the count to restore with them (a resumed run).
  std::vector<CarriedState> carried_state(const std::string& prefix) {
    return {{prefix + "delayed_states", &states_}, {prefix + "delayed_actions", &actions_}};
  }
  void restore_held(int held);

  // The held pairs (device): slot 0 = s_{k-2}, a_{k-2} once two are held, slot 1 = the later.
  const float* held_state(int slot) const { return states_.data() + slot * state_floats_ * envs_; }
  const float* held_action(int slot) const { return actions_.data() + slot * map_floats_ * envs_; }

 private:
  void keep(int slot, const float* state, const float* action);
  const Context& ctx_;
  int envs_;
  int64_t state_floats_, map_floats_;
  int held_ = 0;
  Buffer<float> states_, actions_;  // 2 x envs x (C x G x G), 2 x envs x (G x G)
};

}  // namespace strehl
