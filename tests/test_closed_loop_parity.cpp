// The linear loop on the GPU against the CPU oracle on the small system: the interaction matrix,
// one integrator update, a short closed loop; the GPU batch of varied environments against single
// GPU runs; the zero-delay frame (two graphs) replayed equal to direct launches; and the U-Net's
// correction beside the linear product (two streams) equal to the two in order. Skips without a GPU
// (but the last runs on the CPU too).
#include <cmath>
#include <random>

#include "engine/calibration/calibration.h"
#include "engine/control/closed_loop.h"
#include "engine/core/cuda_graph.h"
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

// A stand-in for the U-Net: device work of its own in the stream (a copy of the "camera").
class CameraCopy : public CorrectionSource {
 public:
  CameraCopy(const Context& ctx, int size) : ctx_(ctx), out_(Buffer<float>::zeros(ctx, {size})) {}
  const float* correction(const float* camera) override {
    ctx_.copy_on_device(out_.data(), camera, out_.bytes());
    return out_.data();
  }

 private:
  const Context& ctx_;
  Buffer<float> out_;
};

// Integrator::reconstruct(measurement, source, camera), whose linear product runs on a second stream
// on the GPU, gives the bits of the product then the correction in one stream: over 4 frames,
// replayed as a CUDA graph against direct launches.
void expect_reconstruct_beside_equals_in_order(const Context& ctx) {
  auto cpu = testing::cpu_context();
  SystemConfig c = small_config();
  Calibration cal = testing::calibrate(*cpu, c);
  const int m = int(cal.imat.matrix.rows()), n = int(cal.valid_actuators.size()), envs = 2;
  std::mt19937 rng(5);
  std::normal_distribution<float> normal(0.f, 0.05f);
  std::vector<float> signals(size_t(m) * envs), camera(size_t(n + 2) * envs);
  for (float& v : signals) v = normal(rng);
  for (float& v : camera) v = 40.f * normal(rng);  // volts
  auto d_signals = Buffer<float>::from_host(ctx, {envs, m}, signals);
  auto d_camera = Buffer<float>::from_host(ctx, {envs, n + 2}, camera);
  Integrator in_order(ctx, c.control, cal.command, cal.basis, n, envs), beside(ctx, c.control, cal.command, cal.basis, n, envs);
  CameraCopy source_a(ctx, envs * (n + 2)), source_b(ctx, envs * (n + 2));
  CudaGraph graph(ctx);
  for (int frame = 0; frame < 4; ++frame) {
    in_order.reconstruct(d_signals.data(), source_a.correction(d_camera.data()));
    in_order.integrate();
    graph.run({d_signals.data(), d_camera.data()}, [&] {
      beside.reconstruct(d_signals.data(), source_b, d_camera.data());
      beside.integrate();
    });
    const size_t count = size_t(envs) * (n + 2);
    const auto z = download(ctx, beside.z(), count);
    ASSERT_EQ(z, download(ctx, in_order.z(), count)) << "frame " << frame;
    ASSERT_EQ(download(ctx, beside.command(), count), download(ctx, in_order.command(), count)) << "frame " << frame;
    double norm = 0;
    for (float v : z) norm += std::fabs(v);
    ASSERT_GT(norm, 1.0);
  }
}

TEST(ClosedLoop, ReconstructBesideTheUNetEqualsInOrderOnTheCpu) {
  expect_reconstruct_beside_equals_in_order(*testing::cpu_context());
}

TEST(ClosedLoopParity, ReconstructBesideTheUNetEqualsInOrderOnTheGpu) {
  STREHL_GPU_OR_SKIP(gpu);
  expect_reconstruct_beside_equals_in_order(*gpu);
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
