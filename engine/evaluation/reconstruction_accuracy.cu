#include "engine/evaluation/reconstruction_accuracy.h"

#include <algorithm>
#include <cmath>

#include "engine/control/integrator.h"
#include "engine/optics/deformable_mirror.h"
#include "engine/optics/pupil.h"
#include "engine/optics/tip_tilt_stage.h"
#include "kernels/launch.h"
#include "kernels/random.h"
#include "kernels/reduce.h"

namespace strehl {

void draw_trial_shapes(const Context& ctx, int64_t first_trial, int envs, int hddm, const float* hddm_sigma_v,
                       const float* tt_sigma_v, uint32_t seed, float* hddm_v, float* tt_v) {
  const int per_trial = hddm + 2;
  const RandomKey key{seed, uint32_t(RandomStream::reconstruction_trials)};
  for_each(ctx, int64_t(envs) * per_trial, [=] STREHL_HD(int64_t i) {
    const int64_t e = i / per_trial;
    const int j = int(i % per_trial);
    const uint64_t index = uint64_t(first_trial + e) * uint64_t(per_trial) + uint64_t(j);
    const float normal = float(standard_normal(key, index, 0));
    if (j < hddm)
      hddm_v[e * hddm + j] = hddm_sigma_v[e] * normal;
    else
      tt_v[e * 2 + (j - hddm)] = tt_sigma_v[e] * normal;
  });
}

void add_arrays(const Context& ctx, const float* a, const float* b, int64_t n, float* out) {
  for_each(ctx, n, [=] STREHL_HD(int64_t i) { out[i] = a[i] + b[i]; });
}

std::vector<double> pupil_rms(const Context& ctx, const float* opd, const float* mask, int envs, int64_t pixels,
                              int64_t valid_pixels, float* scratch) {
  // Two passes (the piston first, then the spread about it): one pass of sum and sum of squares in
  // float loses the RMS under a piston much larger than it.
  float* piston = scratch + int64_t(envs) * pixels;  // the two sums sit after the per-pixel terms
  float* spread = piston + envs;
  for_each(ctx, int64_t(envs) * pixels, [=] STREHL_HD(int64_t i) { scratch[i] = opd[i] * mask[i % pixels]; });
  segmented_sum(ctx, scratch, envs, pixels, piston);
  const float inverse_count = 1.f / float(valid_pixels);
  for_each(ctx, int64_t(envs) * pixels, [=] STREHL_HD(int64_t i) {
    const float v = (opd[i] - piston[i / pixels] * inverse_count) * mask[i % pixels];
    scratch[i] = v * v;
  });
  segmented_sum(ctx, scratch, envs, pixels, spread);
  std::vector<float> host(size_t(2) * envs);
  ctx.copy_to_host(host.data(), piston, sizeof(float) * host.size());
  std::vector<double> rms(envs);
  for (int e = 0; e < envs; ++e) rms[e] = std::sqrt(double(host[envs + e]) / double(valid_pixels));
  return rms;
}

std::vector<ReconstructionTrial> measure_reconstruction_accuracy(const Context& ctx, const SystemConfig& config,
                                                                 const Calibration& calibration,
                                                                 const ReconstructionAccuracySpec& spec,
                                                                 const CorrectionFactory& nonlinear) {
  const int levels = int(spec.hddm_sigma_um.size());
  STREHL_REQUIRE(levels > 0 && int(spec.tt_sigma_mas.size()) == levels, "reconstruction accuracy: ", levels,
                 " HDDM levels but ", spec.tt_sigma_mas.size(), " TT levels (they pair by index)");
  STREHL_REQUIRE(spec.shapes >= 1 && spec.iterations >= 1 && spec.batch >= 1, "reconstruction accuracy: shapes (",
                 spec.shapes, "), iterations (", spec.iterations, ") and batch (", spec.batch, ") must be >= 1");
  for (int i = 0; i < levels; ++i)
    STREHL_REQUIRE(spec.hddm_sigma_um[i] >= 0 && spec.tt_sigma_mas[i] >= 0, "reconstruction accuracy: level ", i,
                   " has a negative RMS (HDDM ", spec.hddm_sigma_um[i], " um, TT ", spec.tt_sigma_mas[i], " mas)");
  const int64_t trials = int64_t(levels) * spec.shapes;
  const int B = int(std::min<int64_t>(spec.batch, trials));
  const int n = int(calibration.valid_actuators.size()), P = config.pupil.pixels;
  const int64_t pixels = int64_t(P) * P;

  Pupil pupil(ctx, config.telescope, P);
  DeformableMirror hddm(ctx, config.dm, pupil);
  hddm.select(calibration.valid_actuators);
  TipTiltStage tip_tilt(ctx, config.dm.tt_arcsec_per_volt, pupil);
  PyramidWfs wfs(ctx, config.wfs, config.telescope, pupil, B, config.loop.frame_s, spec.seed);
  std::unique_ptr<CorrectionSource> source = nonlinear ? nonlinear(wfs, B) : nullptr;
  ControlConfig unit = config.control;  // unit gain, no delay: C_k = F(C_{k-1} + c_k)
  unit.gain_hddm = unit.gain_tt = unit.tt_gain_factor = unit.gain_nl = 1.0;
  unit.delay_frames = 0;

  Buffer<float> shape_h(ctx, {B, n}), shape_tt(ctx, {B, 2}), total_h(ctx, {B, n}), total_tt(ctx, {B, 2});
  Buffer<float> opd(ctx, {B, P, P}), scratch(ctx, {B * pixels + 2 * B});
  std::vector<ReconstructionTrial> result;
  result.reserve(size_t(trials));
  for (int64_t first = 0; first < trials; first += B) {
    // Trials past the end (a partial last batch) are drawn and run like the others, then dropped.
    std::vector<float> sigma_h(B), sigma_tt(B);
    for (int e = 0; e < B; ++e) {
      const int level = int(std::min<int64_t>((first + e) / spec.shapes, levels - 1));
      sigma_h[e] = float(spec.hddm_sigma_um[level] / config.dm.um_per_volt);
      sigma_tt[e] = float(spec.tt_sigma_mas[level] * 1e-3 / config.dm.tt_arcsec_per_volt);
    }
    const auto d_sigma_h = Buffer<float>::from_host(ctx, {B}, sigma_h);
    const auto d_sigma_tt = Buffer<float>::from_host(ctx, {B}, sigma_tt);
    draw_trial_shapes(ctx, first, B, n, d_sigma_h.data(), d_sigma_tt.data(), spec.seed, shape_h.data(), shape_tt.data());
    Integrator integrator(ctx, unit, calibration.command, calibration.basis, n, B);
    integrator.set_linear_enabled(!source);

    // opd = OPD of shape + C (C = the integrator's commands; zero before the first update).
    auto build_opd = [&](bool with_commands) {
      opd.fill_zero();
      const float* h = shape_h.data();
      const float* t = shape_tt.data();
      if (with_commands) {
        add_arrays(ctx, shape_h.data(), integrator.hddm_commands(), int64_t(B) * n, total_h.data());
        add_arrays(ctx, shape_tt.data(), integrator.tt_commands(), int64_t(B) * 2, total_tt.data());
        h = total_h.data();
        t = total_tt.data();
      }
      hddm.add_opd(h, B, opd.data());
      tip_tilt.add_opd(t, B, opd.data());
    };
    build_opd(false);
    const std::vector<double> input = pupil_rms(ctx, opd.data(), pupil.mask(), B, pixels, pupil.valid_count(), scratch.data());
    std::vector<std::vector<double>> residual(spec.iterations);
    for (int k = 0; k < spec.iterations; ++k) {
      wfs.sense(opd.data(), uint64_t(first / B) * uint64_t(spec.iterations) + uint64_t(k), true);
      const float* correction = source ? source->correction(wfs.noisy_image()) : nullptr;
      integrator.update(wfs.measurement(), correction);
      build_opd(true);
      residual[k] = pupil_rms(ctx, opd.data(), pupil.mask(), B, pixels, pupil.valid_count(), scratch.data());
    }
    for (int e = 0; e < B && first + e < trials; ++e) {
      ReconstructionTrial t;
      t.level = int((first + e) / spec.shapes);
      t.shape = int((first + e) % spec.shapes);
      t.input_rms_um = input[e];
      for (int k = 0; k < spec.iterations; ++k) t.residual_rms_um.push_back(residual[k][e]);
      result.push_back(std::move(t));
    }
  }
  return result;
}

}  // namespace strehl
