// The linear loop on the GPU against the CPU oracle on the small system: the interaction matrix,
// one integrator update, a short closed loop; the GPU batch of varied environments against single
// GPU runs; and the zero-delay frame (two graphs) replayed equal to direct launches. Skips without a GPU.
#include <random>

#include "engine/calibration/calibration.h"
#include "engine/control/closed_loop.h"
#include "engine/env_grid.h"
#include "tests/test_inputs.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

using testing::download;
using testing::small_config;

// LE Strehl per env after `frames` closed-loop frames of the grid's environments.
std::vector<float> closed_loop(const Context& ctx, const SystemConfig& c, const Calibration& cal,
                               const std::vector<EnvSetting>& grid, int frames, bool graphs = true) {
  AoEnv env(ctx, c, conditions_of(grid));
  env.hddm().select(cal.valid_actuators);
  Integrator integrator(ctx, c.control, cal.command, cal.basis, env.hddm().actuator_count(), env.envs());
  integrator.set_gains(gains_of(grid, &EnvSetting::gain_hddm), gains_of(grid, &EnvSetting::gain_tt));
  ClosedLoop loop(env, &integrator);
  loop.set_use_graphs(graphs);  // the frame's graphs and the update's
  for (int f = 0; f < frames; ++f) loop.step();
  return env.science().long_exposure_strehl_host();
}

TEST(ClosedLoopParity, InteractionMatrixAndUpdateMatchCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  SystemConfig c = small_config();
  Calibration on_cpu = testing::calibrate(*cpu, c), on_gpu = testing::calibrate(*gpu, c);
  ASSERT_EQ(on_gpu.valid_actuators, on_cpu.valid_actuators);
  const double scale = on_cpu.imat.matrix.cwiseAbs().maxCoeff();
  EXPECT_LT((on_gpu.imat.matrix - on_cpu.imat.matrix).cwiseAbs().maxCoeff(), 1e-4 * scale);
  // One update of 3 envs from the same signals and the same command matrix.
  const int m = int(on_cpu.imat.matrix.rows()), n = int(on_cpu.valid_actuators.size()), envs = 3;
  std::mt19937 rng(3);
  std::normal_distribution<float> normal(0.f, 0.05f);
  std::vector<float> signals(size_t(m) * envs);
  for (float& v : signals) v = normal(rng);
  std::vector<float> hddm[2], tt[2];
  int i = 0;
  for (const Context* ctx : {cpu.get(), gpu.get()}) {
    c.control.delay_frames = 1;
    Integrator integrator(*ctx, c.control, on_cpu.command, on_cpu.basis, n, envs);
    auto d = Buffer<float>::from_host(*ctx, {envs, m}, signals);
    integrator.update(d.data());
    integrator.update(d.data());
    hddm[i] = download(*ctx, integrator.hddm_commands(), size_t(envs) * n);
    tt[i] = download(*ctx, integrator.tt_commands(), size_t(envs) * 2);
    ++i;
  }
  EXPECT_LT(testing::relative_l2(hddm[1], hddm[0]), 1e-5);
  EXPECT_LT(testing::relative_l2(tt[1], tt[0]), 1e-5);
}

TEST(ClosedLoopParity, ShortLoopMatchesCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  SystemConfig c = small_config();
  Calibration cal = testing::calibrate(*cpu, c);
  auto grid = expand_grid(c, 2, {});
  auto le_cpu = closed_loop(*cpu, c, cal, grid, 60), le_gpu = closed_loop(*gpu, c, cal, grid, 60);
  // Same noise streams; rare Poisson draws at a rounding boundary make the runs drift apart slowly.
  for (int e = 0; e < 2; ++e) EXPECT_NEAR(le_gpu[e], le_cpu[e], 0.02 * le_cpu[e]) << "env " << e;
}

TEST(ClosedLoopParity, VariedGpuBatchEqualsSingleGpuRuns) {
  STREHL_GPU_OR_SKIP(gpu);
  SystemConfig c = small_config();
  Calibration cal = testing::calibrate(*gpu, c);
  auto grid = expand_grid(c, 2, {parse_variation("magnitude=3,8"), parse_variation("gain=0.7,0.3")});
  auto batch = closed_loop(*gpu, c, cal, grid, 60);
  for (size_t e = 0; e < grid.size(); ++e) {
    auto single = closed_loop(*gpu, c, cal, {grid[e]}, 60);
    // cuBLAS may block a GEMM differently for 8 columns than for 1.
    EXPECT_NEAR(single[0], batch[e], 1e-3 * single[0]) << "env " << e;
  }
}

TEST(ClosedLoopParity, ZeroDelayGraphsReplayEqualDirectLaunches) {
  STREHL_GPU_OR_SKIP(gpu);
  SystemConfig c = small_config();
  c.control.delay_frames = 0;
  Calibration cal = testing::calibrate(*gpu, c);
  auto grid = expand_grid(c, 2, {});
  EXPECT_EQ(closed_loop(*gpu, c, cal, grid, 30, true), closed_loop(*gpu, c, cal, grid, 30, false));
}

}  // namespace
}  // namespace strehl
