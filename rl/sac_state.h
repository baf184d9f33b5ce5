// The SAC state (SPEC.md section 5; paper_code.md section 5, build_state): per env 10 channels on
// the virtual-DM grid, every channel in units of 10 V (10 V = 0.1 um on the HDDM), 0 off the mask:
//   0-3  TT command at t-3, t-2, t-1, t projected onto the HDDM grid with tt2pzt (oldest first)
//   4-7  HDDM command at t-3, t-2, t-1, t
//   8    HDDM part of z_t (the gained combined reconstruction)
//   9    TT part of z_t projected with tt2pzt
// "t" is the command just sent. The history is a 4-deep shift register per env on the device
// (raw volts, zero at reset), advanced by push(C_t) once a frame; a shift, not a moving head, so
// that a captured CUDA graph replays it unchanged. Commands and z are envs x (n + 2) volts, HDDM
// first then the 2 TT axes (the integrator's layout).
#pragma once
#include <cstdint>

#include "engine/core/buffer.h"
#include "engine/core/carried_state.h"
#include "rl/sac_grid.h"

namespace strehl {

constexpr int kSacStateChannels = 10;
constexpr int kSacHistoryFrames = 4;
constexpr float kSacStateVolts = 10.f;  // dm_std = dm_residual_std = 10 in the authors' code

class SacState {
 public:
  // Keeps a reference to grid, which must outlive it.
  SacState(const SacGrid& grid, int envs, float volts_per_unit = kSacStateVolts);

  // All envs' history back to zero (a new episode).
  void reset();
  // C_t (envs x (n + 2) volts, device) enters the history as time t; t-3 drops out.
  void push(const float* command_v);
  // state (envs x 10 x px x px, device) from the history and z_t (envs x (n + 2) volts, device).
  void build(const float* z_v, float* state) const;

  int envs() const { return envs_; }
  int64_t state_size() const { return kSacStateChannels * grid_.plane(); }  // floats per env
  // envs x 4 x (n + 2) volts, slot 0 = t-3, slot 3 = t (device).
  const float* history() const { return history_.data(); }
  std::vector<CarriedState> carried_state(const std::string& prefix) {
    return {{prefix + "history", &history_}};
  }

 private:
  const SacGrid& grid_;
  int envs_;
  float volts_per_unit_;
  Buffer<float> history_;
};

// The kernels (public: CUDA device lambdas need enclosing functions with external linkage).
// history (envs x 4 x total): slots 0..2 <- 1..3, slot 3 <- command (envs x total).
void shift_command_history(const Context& ctx, const float* command_v, int envs, int total, float* history);
void build_sac_state(const SacGrid& grid, const float* history, const float* z_v, int envs, float volts_per_unit,
                     float* state);

}  // namespace strehl
