// The linear closed loop on the small system: the delay line puts the command from the exposure of
// frame k on the mirror at frame k + delay, the loop converges far above open loop, stays stable at
// g = 0.99 for 5000 frames, and a batch of B environments equals B single runs (bitwise on the CPU).
#include "engine/ao_env.h"
#include "engine/calibration/calibration.h"
#include "engine/control/integrator.h"
#include "tests/test_inputs.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

// Runs `frames` frames and returns the long-exposure Strehl of each env over the last `window` frames.
std::vector<float> run_loop(SystemConfig c, int envs, int frames, int window, bool closed) {
  auto ctx = testing::cpu_context();
  AoEnv env(*ctx, c, envs);
  std::unique_ptr<Integrator> integrator;
  if (closed) {
    Calibration cal = calibrate_system(*ctx, c, env.pupil(), env.hddm(), env.tip_tilt(), 16);
    integrator = std::make_unique<Integrator>(*ctx, c.control, cal.command, cal.basis, env.hddm().actuator_count(), envs);
  }
  for (int f = 0; f < frames; ++f) {
    if (f == frames - window) env.science().reset_long_exposure();
    if (integrator) {
      env.step(integrator->hddm_commands(), integrator->tt_commands());
      integrator->update(env.wfs().measurement());
    } else {
      env.step(nullptr, nullptr);
    }
  }
  return env.science().long_exposure_strehl_host();
}

TEST(ClosedLoop, CommandReachesTheMirrorAfterTheDelay) {
  auto ctx = testing::cpu_context();
  SystemConfig c = testing::small_config();
  Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
  DeformableMirror hddm(*ctx, c.dm, pupil);
  TipTiltStage tip_tilt(*ctx, c.dm.tt_arcsec_per_volt, pupil);
  Calibration cal = calibrate_system(*ctx, c, pupil, hddm, tip_tilt, 16);
  const int m = int(cal.imat.matrix.rows()), n = hddm.actuator_count();
  // A signal that the command matrix turns into a non-zero command: the response to one mode.
  Eigen::VectorXd mode_signal = cal.imat.matrix * cal.command.btt_filtered.col(3);
  std::vector<float> signal(m), zero(m, 0.f);
  for (int i = 0; i < m; ++i) signal[i] = float(mode_signal(i));
  for (int delay = 1; delay <= 3; ++delay) {
    c.control.delay_frames = delay;
    Integrator integrator(*ctx, c.control, cal.command, cal.basis, n, 1);
    auto d_signal = Buffer<float>::from_host(*ctx, {1, m}, signal), d_zero = Buffer<float>::from_host(*ctx, {1, m}, zero);
    // Exposure of frame 0 carries the signal; the command after update u is applied at frame u + 1.
    for (int u = 0; u < 4; ++u) {
      integrator.update(u == 0 ? d_signal.data() : d_zero.data());
      std::vector<float> applied(n);
      ctx->copy_to_host(applied.data(), integrator.hddm_commands(), n * sizeof(float));
      double norm = 0;
      for (float v : applied) norm += double(v) * v;
      const int frame_applied = u + 1;
      if (frame_applied < delay)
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

TEST(ClosedLoop, BatchEqualsSingleRunsBitwiseOnCpu) {
  SystemConfig c = testing::small_config();
  auto batch = run_loop(c, 3, 120, 60, true);
  for (int e = 0; e < 3; ++e) {
    SystemConfig one = c;
    one.loop.seed = c.loop.seed + e;
    EXPECT_EQ(run_loop(one, 1, 120, 60, true)[0], batch[e]) << "env " << e;
  }
}

}  // namespace
}  // namespace strehl
