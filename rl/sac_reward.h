// The per-actuator SAC reward (SPEC.md section 5; paper_code.md section 5, calculate_reward with
// "2d_actuators" and the neighbour penalty of the main loop), a px x px map per env, 0 off the mask:
//   r(i) = -reward_scale R(i)^2 / divisor_px - penalty_weight p(i)
//   R = z_hddm + tt2pzt z_tt                       (volts: the gained reconstruction z of the state)
//   p(i) = (c_i - c_j*)^2 if |c_i| > |c_j*|, else 0  (volts^2; c = HDDM part of the latest command)
//   j* = argmax over the valid 4-neighbours j of (c_i - c_j)^2, the first of equal maxima in the order
//        up, down, left, right (GridNeighbour); p = 0 for an actuator with no valid neighbour.
// Cells off the mask and outside the grid are never neighbours (no zero padding, no wrap).
#pragma once
#include <cstdint>

#include "rl/sac_grid.h"

namespace strehl {

struct SacRewardConfig {
  double reward_scale = 10;      // README --reward_scale 10 (code default 1)
  double penalty_weight = 1e-5;  // per volt^2, README --value_commands_deltapos 0.00001
  double divisor_px = 1600;      // the authors divide by the 40 x 40 grid, not the valid count; kept on any grid
};

// Per-env logging terms, means over the n valid actuators (envs x 4 floats, in this order):
//   total   mean r(i), the map's mean on the mask
//   hddm    mean -reward_scale z_hddm(i)^2 / divisor_px: the reward the HDDM residual alone would give
//   tt      mean -reward_scale (tt2pzt z_tt)(i)^2 / divisor_px: the same for the TT residual alone
//   penalty mean penalty_weight p(i) (>= 0, reward units): what the penalty takes off
// total = mean(-reward_scale R^2 / divisor_px) - penalty; hddm + tt differ from that first mean by the
// cross term -2 reward_scale z_hddm tt2pzt z_tt / divisor_px, so they do not add up to it.
enum SacRewardTerm : int { reward_total = 0, reward_hddm = 1, reward_tt = 2, reward_penalty = 3 };
constexpr int kSacRewardTerms = 4;

class SacReward {
 public:
  // Keeps a reference to grid, which must outlive it.
  SacReward(const SacGrid& grid, int envs, SacRewardConfig config = {});

  // z_v, command_v: envs x (n + 2) volts (HDDM first, then TT; only the command's HDDM part is used).
  // reward: envs x px x px. means (optional): envs x 4, the terms above. All on the device.
  void compute(const float* z_v, const float* command_v, float* reward, float* means = nullptr);

  const SacRewardConfig& config() const { return config_; }
  int envs() const { return envs_; }

 private:
  const SacGrid& grid_;
  int envs_;
  SacRewardConfig config_;
  Buffer<float> terms_, sums_;  // envs x 4 x n per-actuator terms, envs x 4 sums
};

// The kernels (public: CUDA device lambdas need enclosing functions with external linkage).
// reward (envs x plane) is written on the actuator cells only: the caller zeroes it first. terms
// (envs x 4 x n, optional) gets the per-actuator values of the four logging terms.
void sac_reward_on_actuators(const SacGrid& grid, const float* z_v, const float* command_v, int envs,
                             const SacRewardConfig& config, float* reward, float* terms);
// means[s] = sums[s] / count for s < segments.
void divide_by_count(const Context& ctx, const float* sums, int segments, int count, float* means);

}  // namespace strehl
