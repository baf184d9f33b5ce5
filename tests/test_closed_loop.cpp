// The linear closed loop on the small system: the delay line puts the command from the exposure of
// frame k on the mirror at frame k + delay, the loop converges far above open loop, stays stable at
// g = 0.99 for 5000 frames, a shorter delay corrects better, and a batch of B environments (also
// ones that differ in seed, r0, magnitude and gains) equals B single runs (bitwise on the CPU).
#include "engine/ao_env.h"
#include "engine/calibration/calibration.h"
#include "engine/control/closed_loop.h"
#include "engine/control/integrator.h"
#include "engine/env_grid.h"
#include "tests/test_inputs.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

// Runs `frames` frames of the environments of `grid` and returns the long-exposure Strehl of each
// env over the last `window` frames.
std::vector<float> run_grid(const SystemConfig& c, const std::vector<EnvSetting>& grid, int frames, int window, bool closed) {
  auto ctx = testing::cpu_context();
  AoEnv env(*ctx, c, conditions_of(grid));
  std::unique_ptr<Integrator> integrator;
  if (closed) {
    Calibration cal = calibrate_system(*ctx, c, env.pupil(), env.hddm(), env.tip_tilt(), 16);
    integrator = std::make_unique<Integrator>(*ctx, c.control, cal.command, cal.basis, env.hddm().actuator_count(),
                                              env.envs());
    integrator->set_gains(gains_of(grid, &EnvSetting::gain_hddm), gains_of(grid, &EnvSetting::gain_tt));
  }
  ClosedLoop loop(env, integrator.get());
  for (int f = 0; f < frames; ++f) {
    if (f == frames - window) env.science().reset_long_exposure();
    loop.step();
  }
  return env.science().long_exposure_strehl_host();
}

std::vector<float> run_loop(const SystemConfig& c, int envs, int frames, int window, bool closed) {
  return run_grid(c, expand_grid(c, envs, {}), frames, window, closed);
}

TEST(ClosedLoop, CommandReachesTheMirrorAfterTheDelay) {
  auto ctx = testing::cpu_context();
  SystemConfig c = testing::small_config();
  Calibration cal = testing::calibrate(*ctx, c);
  const int m = int(cal.imat.matrix.rows()), n = int(cal.valid_actuators.size());
  // A signal that the command matrix turns into a non-zero command: the response to one mode.
  Eigen::VectorXd mode_signal = cal.imat.matrix * cal.command.btt_filtered.col(3);
  std::vector<float> signal(m), zero(m, 0.f);
  for (int i = 0; i < m; ++i) signal[i] = float(mode_signal(i));
  for (int delay = 0; delay <= 3; ++delay) {
    c.control.delay_frames = delay;
    Integrator integrator(*ctx, c.control, cal.command, cal.basis, n, 1);
    auto d_signal = Buffer<float>::from_host(*ctx, {1, m}, signal), d_zero = Buffer<float>::from_host(*ctx, {1, m}, zero);
    // Exposure of frame 0 carries the signal; the command after update u is applied at frame u + 1
    // (delay 0: already to the science exposure of frame u, which ClosedLoop orders).
    for (int u = 0; u < 4; ++u) {
      integrator.update(u == 0 ? d_signal.data() : d_zero.data());
      std::vector<float> applied(n);
      ctx->copy_to_host(applied.data(), integrator.hddm_commands(), n * sizeof(float));
      double norm = 0;
      for (float v : applied) norm += double(v) * v;
      const int frame_applied = u + 1;
      if (frame_applied < std::max(delay, 1))
        EXPECT_EQ(norm, 0.0) << "delay " << delay << ": command on the mirror at frame " << frame_applied;
      else
        EXPECT_GT(norm, 0.0) << "delay " << delay << ": no command at frame " << frame_applied;
    }
  }
}

TEST(ClosedLoop, ConvergesFarAboveOpenLoop) {
  SystemConfig c = testing::small_config();
  float open = run_loop(c, 1, 600, 300, false)[0];
  float closed = run_loop(c, 1, 600, 300, true)[0];
  EXPECT_GT(closed, 0.6f) << "open loop " << open;
  EXPECT_GT(closed, 3 * open);
  EXPECT_LT(closed, 0.95f);  // below the fitting-error bound of this 8x8 system (~0.89 at 1.6 um)
}

TEST(ClosedLoop, StableAtGain099For5000Frames) {
  SystemConfig c = testing::small_config();
  c.control.gain_hddm = c.control.gain_tt = 0.99;
  c.wfs.magnitude = 0;  // flux-rich: the paper's g = 0.99 case
  float le = run_loop(c, 1, 5000, 1000, true)[0];
  EXPECT_GT(le, 0.5f);
}

TEST(ClosedLoop, ShorterDelayCorrectsBetter) {
  SystemConfig c = testing::small_config();
  c.control.gain_hddm = c.control.gain_tt = 0.5;
  c.wfs.magnitude = 0;  // little noise: the delay is what limits the loop
  std::vector<double> mean(3, 0.0);
  for (int delay = 0; delay <= 2; ++delay) {
    c.control.delay_frames = delay;
    for (float le : run_loop(c, 2, 250, 200, true)) mean[delay] += le / 2;
  }
  EXPECT_GT(mean[0], mean[1]);
  EXPECT_GT(mean[1], mean[2]);
}

TEST(ClosedLoop, VariedBatchEqualsSingleRuns) {
  SystemConfig c = testing::small_config();
  // Three envs that differ in seed, magnitude and gains (bitwise), and one at another r0, whose
  // screens are the reference screens rescaled at read time (float rounding only).
  std::vector<EnvSetting> grid(4);
  grid[0].condition = {1234, c.atmosphere.r0_m, 6.0};
  grid[0].gain_hddm = 0.5, grid[0].gain_tt = 0.4;
  grid[1].condition = {77, c.atmosphere.r0_m, 3.0};
  grid[1].gain_hddm = 0.9, grid[1].gain_tt = 0.2;
  grid[2].condition = {5, c.atmosphere.r0_m, 9.0};
  grid[2].gain_hddm = 0.3, grid[2].gain_tt = 0.3;
  grid[3].condition = {1234, 0.2, 6.0};
  grid[3].gain_hddm = 0.5, grid[3].gain_tt = 0.4;
  auto batch = run_grid(c, grid, 80, 40, true);
  for (int e = 0; e < 4; ++e) {
    SystemConfig one = c;
    one.loop.seed = grid[e].condition.seed;
    one.atmosphere.r0_m = grid[e].condition.r0_m;
    one.wfs.magnitude = grid[e].condition.magnitude;
    one.control.gain_hddm = grid[e].gain_hddm;
    one.control.gain_tt = grid[e].gain_tt;
    const float single = run_loop(one, 1, 80, 40, true)[0];
    if (e < 3)
      EXPECT_EQ(single, batch[e]) << "env " << e;
    else
      EXPECT_NEAR(single, batch[e], 2e-3 * single) << "env at r0 0.2";
  }
}

// The authors' experiment 6 (paper_code.md, "TT gain /10"): the TT entries of z, linear and U-Net parts,
// are scaled in the integration only; z itself, which the SAC state and reward read, keeps the full gain.
TEST(ClosedLoop, TtGainFactorScalesTheTtIntegrationOnly) {
  SystemConfig c = testing::small_config();
  c.control.gain_hddm = 0.6;
  c.control.gain_tt = 0.5;
  c.control.tt_gain_factor = 0.1;
  auto grid = expand_grid(c, 2, {parse_variation("gain=0.8,0.4")});
  ASSERT_EQ(grid.size(), 4u);
  EXPECT_DOUBLE_EQ(grid[0].gain_hddm, 0.8);
  EXPECT_DOUBLE_EQ(grid[0].gain_tt, 0.8);  // the gains as given; the factor acts in the integrator
  EXPECT_DOUBLE_EQ(grid[3].gain_tt, 0.4);
  // One update: the TT command is 0.1 x, z is not; the U-Net's TT part is scaled the same way.
  auto ctx = testing::cpu_context();
  Calibration cal = testing::calibrate(*ctx, c);
  const int m = int(cal.imat.matrix.rows());
  Eigen::VectorXd tilt_signal = cal.imat.matrix.col(cal.imat.matrix.cols() - 2);
  std::vector<float> signal(m);
  for (int i = 0; i < m; ++i) signal[i] = float(tilt_signal(i));
  auto d_signal = Buffer<float>::from_host(*ctx, {1, m}, signal);
  const int n = int(cal.valid_actuators.size());
  std::vector<float> nonlinear(n + 2, 0.f);
  nonlinear[n] = 2.f;  // a U-Net correction of 2 V on the first TT axis
  auto d_nonlinear = Buffer<float>::from_host(*ctx, {1, n + 2}, nonlinear);
  std::vector<float> tt[2], z[2], tt_nl[2];
  for (int k = 0; k < 2; ++k) {
    c.control.tt_gain_factor = k == 0 ? 1.0 : 0.1;
    c.control.delay_frames = 1;
    Integrator integrator(*ctx, c.control, cal.command, cal.basis, n, 1);
    integrator.update(d_signal.data());
    tt[k] = testing::download(*ctx, integrator.tt_commands(), 2);
    z[k] = testing::download(*ctx, integrator.z(), n + 2);
    Integrator with_unet(*ctx, c.control, cal.command, cal.basis, n, 1);
    with_unet.set_linear_enabled(false);
    with_unet.update(d_signal.data(), d_nonlinear.data());
    tt_nl[k] = testing::download(*ctx, with_unet.tt_commands(), 2);
  }
  EXPECT_NEAR(tt[0][0], -0.5, 0.01);  // -g x (one volt of the first TT axis)
  EXPECT_NEAR(tt[1][0], 0.1f * tt[0][0], 1e-6);
  EXPECT_NEAR(tt[1][1], 0.1f * tt[0][1], 1e-6);
  EXPECT_EQ(z[1], z[0]) << "z must keep the full TT gain (the SAC state and reward read it)";
  EXPECT_NEAR(tt_nl[0][0], c.control.gain_nl * 2.0, 0.05);  // g_nl x 2 V, through the modal filter
  EXPECT_NEAR(tt_nl[1][0], 0.1f * tt_nl[0][0], 1e-6);
}

TEST(ClosedLoop, BatchEqualsSingleRunsBitwiseOnCpu) {
  SystemConfig c = testing::small_config();
  auto batch = run_loop(c, 3, 120, 60, true);
  for (int e = 0; e < 3; ++e) {
    SystemConfig one = c;
    one.loop.seed = c.loop.seed + e;
    EXPECT_EQ(run_loop(one, 1, 120, 60, true)[0], batch[e]) << "env " << e;
  }
}

// A resumed training run skips its environments ahead (SacTraining::resume_at): after skip_frames(n),
// the next frame's turbulence and WFS measurement (photon noise included) are bit for bit those of
// frame n + 1 of environments that stepped n frames (flat mirrors in both), and not those of frame 1.
TEST(ClosedLoop, SkippedFramesContinueTheTurbulenceAndTheNoise) {
  auto ctx = testing::cpu_context();
  const SystemConfig c = testing::small_config();
  const int envs = 2, skip = 7;
  AoEnv stepped(*ctx, c, envs), skipped(*ctx, c, envs), fresh(*ctx, c, envs);
  for (int f = 0; f < skip; ++f) stepped.step(nullptr, nullptr);
  skipped.skip_frames(skip);
  EXPECT_EQ(skipped.frame(), stepped.frame());
  for (AoEnv* env : {&stepped, &skipped, &fresh}) env->step(nullptr, nullptr);
  auto download = [&](const float* data, int64_t count) {
    std::vector<float> host(size_t(count), 0.f);
    ctx->copy_to_host(host.data(), data, host.size() * sizeof(float));
    return host;
  };
  const int64_t opd = int64_t(envs) * c.pupil.pixels * c.pupil.pixels, slopes = int64_t(envs) * stepped.wfs().measurement_count();
  EXPECT_EQ(download(skipped.turbulence_opd(), opd), download(stepped.turbulence_opd(), opd));
  EXPECT_EQ(download(skipped.wfs().measurement(), slopes), download(stepped.wfs().measurement(), slopes));
  EXPECT_NE(download(skipped.wfs().measurement(), slopes), download(fresh.wfs().measurement(), slopes));
}

}  // namespace
}  // namespace strehl
