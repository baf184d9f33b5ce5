#include "rl/sac_state.h"

#include "kernels/launch.h"

namespace strehl {

SacState::SacState(const SacGrid& grid, int envs, float volts_per_unit)
    : grid_(grid), envs_(envs), volts_per_unit_(volts_per_unit) {
  STREHL_REQUIRE(envs >= 1, "SAC state: ", envs, " environments, need >= 1");
  STREHL_REQUIRE(volts_per_unit > 0, "SAC state: normalisation ", volts_per_unit, " V must be > 0");
  history_ = Buffer<float>::zeros(grid.context(), {envs, kSacHistoryFrames, grid.actuators() + 2});
}

void SacState::reset() { history_.fill_zero(); }

void SacState::push(const float* command_v) {
  shift_command_history(grid_.context(), command_v, envs_, grid_.actuators() + 2, history_.data());
}

void SacState::build(const float* z_v, float* state) const {
  build_sac_state(grid_, history_.data(), z_v, envs_, volts_per_unit_, state);
}

// One thread per (env, command entry) moves that entry through all four slots: no thread reads a
// value another one writes. 4 (n + 2) floats per env: ~21 KB at n = 1300.
void shift_command_history(const Context& ctx, const float* command_v, int envs, int total, float* history) {
  for_each(ctx, int64_t(envs) * total, [=] STREHL_HD(int64_t i) {
    const int64_t e = i / total, j = i % total;
    float* h = history + e * kSacHistoryFrames * total + j;
    for (int s = 0; s + 1 < kSacHistoryFrames; ++s) h[s * total] = h[(s + 1) * total];
    h[(kSacHistoryFrames - 1) * total] = command_v[i];
  });
}

// One thread per state element, each written once (no prior fill): 10 x 1600 x 4 B = 64 KB per env.
void build_sac_state(const SacGrid& grid, const float* history, const float* z_v, int envs, float volts_per_unit,
                     float* state) {
  const int n = grid.actuators(), total = n + 2;
  const int64_t plane = grid.plane(), per_env = kSacStateChannels * plane;
  const int* actuator_at = grid.actuator_at();
  const float* tip = grid.tt2pzt();
  const float* tilt = grid.tt2pzt() + n;
  for_each(grid.context(), int64_t(envs) * per_env, [=] STREHL_HD(int64_t i) {
    const int64_t e = i / per_env, r = i % per_env;
    const int channel = int(r / plane);
    const int a = actuator_at[r % plane];
    if (a < 0) {
      state[i] = 0.f;
      return;
    }
    const float* h = history + e * kSacHistoryFrames * total;
    const float* z = z_v + e * total;
    float v;
    if (channel < kSacHistoryFrames)
      v = tip[a] * h[channel * total + n] + tilt[a] * h[channel * total + n + 1];
    else if (channel < 2 * kSacHistoryFrames)
      v = h[(channel - kSacHistoryFrames) * total + a];
    else if (channel == 2 * kSacHistoryFrames)
      v = z[a];
    else
      v = tip[a] * z[n] + tilt[a] * z[n + 1];
    state[i] = v / volts_per_unit;
  });
}

}  // namespace strehl
