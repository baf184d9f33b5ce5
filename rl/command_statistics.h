// Per-environment diagnostics of what the agent does to the loop, accumulated over a metrics window
// (train-rl's action_rms_v, tt_action_rms_v and clipped_fraction columns): the size of the residual action
// the policy adds on the mirror and on the tip-tilt stage, and how many HDDM commands sit at the clip: what
// to read when a policy drives the loop off (one seed at M 9, r0 0.08 m in the thirty-fifth session
// collapsed for 4k frames, and recovered: its neighbour penalty rose first, then its tip-tilt cost grew
// 250-fold and its HDDM cost 6-fold in one window).
#pragma once
#include <cstdint>

#include "engine/core/context.h"

namespace strehl {

// Per env: the sums of action^2 over the n HDDM entries and over the 2 TT entries (V^2), and the HDDM
// entries at the clip.
constexpr int kCommandStatistics = 3;

// Adds this frame's statistics of every env into sums (envs x 2, on the device): action and command are
// envs x (n + 2) volts, HDDM first then TT; an entry counts as clipped when |command| >= clip_v.
void add_command_statistics(const Context& ctx, int envs, int n, double clip_v, const float* action, const float* command,
                            float* sums);

// The window's figures from sums over `frames` frames: the action's RMS over its n HDDM entries and over
// its 2 TT entries (V), and the fraction of the n HDDM commands at the clip, all frame means.
struct CommandStatistics {
  double action_rms_v = 0, tt_action_rms_v = 0, clipped_fraction = 0;
};
CommandStatistics command_statistics(const float* env_sums, int n, int64_t frames);

}  // namespace strehl
