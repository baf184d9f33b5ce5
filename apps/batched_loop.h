// The loop driver shared by `run`, `scan-gain` and the experiments: B environments laid out by an
// env grid, the linear integrator (or none) with per-environment gains, the Strehl logged per window
// to the console and to metrics.csv, and the final long-exposure PSF and residual OPD written.
#pragma once
#include <string>
#include <vector>

#include "apps/calibration_options.h"
#include "apps/cli_common.h"
#include "engine/env_grid.h"

namespace strehl::cli {

struct LoopSpec {
  std::string controller = "none";  // none | linear
  int frames = 1000;
  int window = 1000;                // frames per logged Strehl window
  int settle = 0;                   // frames run before the first window (not logged)
  std::vector<EnvSetting> envs;
  CalibrationOptions calibration;
  std::string dir;                  // run directory (created by the caller)
  bool write_products = true;       // psf_le.npy/.fits and residual_opd.npy
};

struct LoopOutcome {
  std::vector<float> sr_le, sr_se_mean;  // per environment, over the last window
  int64_t last_window_frames = 0;
  double seconds = 0;  // the frames only (not the calibration)
};

LoopOutcome run_batched_loop(Session& session, const LoopSpec& spec, JsonObject meta);

}  // namespace strehl::cli
