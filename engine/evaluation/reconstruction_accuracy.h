// Experiment 1 of SPEC.md section 6: open-loop reconstruction accuracy. Random mirror shapes (per
// level a per-actuator RMS on the HDDM, in um, and on the TT stage, in mas; N(0, sigma^2) on every
// actuator, as the paper) are the "phase"; the reconstructor sees the WFS image of shape + correction
// with noise on and integrates at unit gain with the phase kept fixed (C_k = F(C_{k-1} + c_k), the
// integrator's modal filter and clip, no delay). The residual is the pupil RMS (piston removed) of the
// OPD of shape + C_k: k = 1 is the one-step reconstruction error, k = 10 the paper's "n = 10".
// The same shapes and the same noise draws serve every reconstructor, so the comparison is paired.
#pragma once
#include <functional>
#include <memory>
#include <vector>

#include "engine/calibration/calibration.h"
#include "engine/control/correction_source.h"
#include "engine/optics/pyramid_wfs.h"

namespace strehl {

struct ReconstructionAccuracySpec {
  // Level i: HDDM actuators ~ N(0, hddm_sigma_um[i]^2), TT ~ N(0, tt_sigma_mas[i]^2), paired by index.
  std::vector<double> hddm_sigma_um = {0.02, 0.04, 0.08, 0.16, 0.32, 0.64, 1.28, 2.56};
  std::vector<double> tt_sigma_mas = {1, 2, 4, 8, 16, 32, 64, 128};
  int shapes = 30;      // random shapes per level
  int iterations = 10;  // fixed-phase unit-gain iterations
  int batch = 256;      // trials per WFS launch
  uint32_t seed = 1;    // shapes (RandomStream::reconstruction_trials) and WFS noise
};

struct ReconstructionTrial {
  int level = 0, shape = 0;
  double input_rms_um = 0;              // pupil RMS of the shape's OPD, piston removed
  std::vector<double> residual_rms_um;  // after iteration 1 .. iterations
};

// Builds the non-linear reconstructor for a WFS of `envs` environments; an empty factory means the
// linear reconstructor c = -cmat s.
using CorrectionFactory = std::function<std::unique_ptr<CorrectionSource>(const PyramidWfs& wfs, int envs)>;

// One trial per (level, shape), level-major.
std::vector<ReconstructionTrial> measure_reconstruction_accuracy(const Context& ctx, const SystemConfig& config,
                                                                 const Calibration& calibration,
                                                                 const ReconstructionAccuracySpec& spec,
                                                                 const CorrectionFactory& nonlinear = {});

// The kernels (public: CUDA device lambdas need functions with external linkage).
// hddm_v (envs x n) and tt_v (envs x 2) ~ N(0, sigma_v[e]^2) with per-env sigmas in volts; trial e of
// the batch is global trial first_trial + e.
void draw_trial_shapes(const Context& ctx, int64_t first_trial, int envs, int hddm, const float* hddm_sigma_v,
                       const float* tt_sigma_v, uint32_t seed, float* hddm_v, float* tt_v);
// out = a + b elementwise (n values).
void add_arrays(const Context& ctx, const float* a, const float* b, int64_t n, float* out);
// Per environment: the pupil RMS of opd (envs x P x P) with the piston removed, in opd's units, on
// the host; scratch holds envs x (P x P + 2) floats.
std::vector<double> pupil_rms(const Context& ctx, const float* opd, const float* mask, int envs, int64_t pixels,
                              int64_t valid_pixels, float* scratch);

}  // namespace strehl
