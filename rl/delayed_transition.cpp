#include "rl/delayed_transition.h"

#include "engine/core/error.h"

namespace strehl {

DelayedTransition::DelayedTransition(const Context& ctx, int envs, int grid_px, int state_channels)
    : ctx_(ctx),
      envs_(envs),
      state_floats_(int64_t(state_channels) * grid_px * grid_px),
      map_floats_(int64_t(grid_px) * grid_px) {
  STREHL_REQUIRE(envs >= 1 && grid_px >= 1 && state_channels >= 1, "delayed transition: ", envs, " envs, ", grid_px,
                 " px, ", state_channels, " channels: all must be >= 1");
  states_ = Buffer<float>::zeros(ctx, {kSacDelayFrames, envs, state_floats_});
  actions_ = Buffer<float>::zeros(ctx, {kSacDelayFrames, envs, map_floats_});
}

void DelayedTransition::restore_held(int held) {
  STREHL_REQUIRE(held >= 0 && held <= kSacDelayFrames, "delayed transition: ", held, " held frames, expected 0 to ",
                 kSacDelayFrames);
  held_ = held;
}

bool DelayedTransition::step(ReplayRing& ring, const float* state, const float* action, const float* reward) {
  STREHL_REQUIRE(ring.envs() == envs_ && ring.state_floats() == state_floats_ && ring.map_floats() == map_floats_,
                 "delayed transition: the replay ring's shape (", ring.envs(), " envs, ", ring.state_floats(), " + ",
                 ring.map_floats(), " floats) differs from this one's (", envs_, ", ", state_floats_, " + ", map_floats_,
                 ")");
  if (held_ < kSacDelayFrames) {
    keep(held_++, state, action);
    return false;
  }
  ring.push(held_state(0), held_action(0), reward, state);
  // Slot 1 (frame k-1) becomes slot 0; frame k goes to slot 1. The slots do not overlap.
  ctx_.copy_on_device(states_.data(), held_state(1), sizeof(float) * size_t(state_floats_ * envs_));
  ctx_.copy_on_device(actions_.data(), held_action(1), sizeof(float) * size_t(map_floats_ * envs_));
  keep(1, state, action);
  return true;
}

void DelayedTransition::keep(int slot, const float* state, const float* action) {
  ctx_.copy_on_device(states_.data() + slot * state_floats_ * envs_, state, sizeof(float) * size_t(state_floats_ * envs_));
  ctx_.copy_on_device(actions_.data() + slot * map_floats_ * envs_, action, sizeof(float) * size_t(map_floats_ * envs_));
}

}  // namespace strehl
