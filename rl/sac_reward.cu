#include "rl/sac_reward.h"

#include <cmath>

#include "kernels/launch.h"
#include "kernels/reduce.h"

namespace strehl {

SacReward::SacReward(const SacGrid& grid, int envs, SacRewardConfig config) : grid_(grid), envs_(envs), config_(config) {
  STREHL_REQUIRE(envs >= 1, "SAC reward: ", envs, " environments, need >= 1");
  STREHL_REQUIRE(config.divisor_px > 0, "SAC reward: divisor_px = ", config.divisor_px, " must be > 0");
  STREHL_REQUIRE(config.penalty_weight >= 0, "SAC reward: penalty_weight = ", config.penalty_weight, " must be >= 0");
  terms_ = Buffer<float>(grid.context(), {envs, kSacRewardTerms, grid.actuators()});
  sums_ = Buffer<float>(grid.context(), {envs, kSacRewardTerms});
}

void SacReward::compute(const float* z_v, const float* command_v, float* reward, float* means) {
  const Context& ctx = grid_.context();
  ctx.fill_zero(reward, sizeof(float) * size_t(envs_) * size_t(grid_.plane()));
  sac_reward_on_actuators(grid_, z_v, command_v, envs_, config_, reward, means ? terms_.data() : nullptr);
  if (!means) return;
  segmented_sum(ctx, terms_.data(), envs_ * kSacRewardTerms, grid_.actuators(), sums_.data());
  divide_by_count(ctx, sums_.data(), envs_ * kSacRewardTerms, grid_.actuators(), means);
}

// One thread per (env, actuator): 2 TT reads, 5 command reads, one map write. ~1300 threads per env.
void sac_reward_on_actuators(const SacGrid& grid, const float* z_v, const float* command_v, int envs,
                             const SacRewardConfig& config, float* reward, float* terms) {
  const int n = grid.actuators(), total = n + 2;
  const int64_t plane = grid.plane();
  const int* cell = grid.cell();
  const int* neighbours = grid.neighbours();
  const float* tip = grid.tt2pzt();
  const float* tilt = grid.tt2pzt() + n;
  const float per_v2 = float(config.reward_scale / config.divisor_px);  // reward per volt^2 of R
  const float weight = float(config.penalty_weight);
  for_each(grid.context(), int64_t(envs) * n, [=] STREHL_HD(int64_t i) {
    const int64_t e = i / n;
    const int a = int(i % n);
    const float* z = z_v + e * total;
    const float* c = command_v + e * total;
    const float hddm = z[a], tt = tip[a] * z[n] + tilt[a] * z[n + 1], residual = hddm + tt;
    // Neighbour penalty: the first largest squared difference, kept only if |c_i| > |c_j*|.
    float largest = -1.f, penalty = 0.f;
    for (int k = 0; k < kGridNeighbours; ++k) {
      const int j = neighbours[a * kGridNeighbours + k];
      if (j < 0) continue;
      const float d = c[a] - c[j], d2 = d * d;
      if (d2 > largest) {
        largest = d2;
        penalty = fabsf(c[a]) > fabsf(c[j]) ? d2 : 0.f;
      }
    }
    const float r = -per_v2 * residual * residual - weight * penalty;
    reward[e * plane + cell[a]] = r;
    if (terms) {
      float* t = terms + e * kSacRewardTerms * n + a;
      t[reward_total * n] = r;
      t[reward_hddm * n] = -per_v2 * hddm * hddm;
      t[reward_tt * n] = -per_v2 * tt * tt;
      t[reward_penalty * n] = weight * penalty;
    }
  });
}

void divide_by_count(const Context& ctx, const float* sums, int segments, int count, float* means) {
  const float inverse = 1.f / float(count);
  for_each(ctx, segments, [=] STREHL_HD(int64_t s) { means[s] = sums[s] * inverse; });
}

}  // namespace strehl
