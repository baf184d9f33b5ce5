// Per-environment diagnostics of what the agent does to the loop, accumulated over a metrics window
// (train-rl's action_rms_v and clipped_fraction columns): the size of the residual action the policy
// adds, and how many HDDM commands sit at the clip: what to read when a policy drives the loop off (one
// seed at M 9, r0 0.08 m in the thirty-fifth session collapsed for 4k frames, and recovered).
#pragma once
#include <cstdint>

#include "engine/core/context.h"

namespace strehl {

constexpr int kCommandStatistics = 2;  // per env: sum over the n + 2 entries of action^2 (V^2), HDDM entries at the clip

// Adds this frame's statistics of every env into sums (envs x 2, on the device): action and command are
// envs x (n + 2) volts, HDDM first then TT; an entry counts as clipped when |command| >= clip_v.
void add_command_statistics(const Context& ctx, int envs, int n, double clip_v, const float* action, const float* command,
                            float* sums);

// The window's figures from sums over `frames` frames: the action's RMS over its n + 2 entries (V) and
// the fraction of the n HDDM commands at the clip, both frame means.
struct CommandStatistics {
  double action_rms_v = 0, clipped_fraction = 0;
};
CommandStatistics command_statistics(const float* env_sums, int n, int64_t frames);

}  // namespace strehl
