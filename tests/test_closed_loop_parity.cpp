// The linear loop on the GPU against the CPU oracle on the small system: the interaction matrix,
// two integrator updates (fp32 and bf16 command matrices; on the CPU bf16 is the rounded matrix), a short closed loop; the GPU batch of varied environments against single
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

// Two integrator updates of `envs` environments from the same signals: HDDM and TT commands.
struct Commands {
  std::vector<float> hddm, tt;
};
Commands two_updates(const Context& ctx, const ControlConfig& control, const Calibration& cal,
                     const std::vector<float>& signals, int envs) {
  const int m = int(cal.imat.matrix.rows()), n = int(cal.valid_actuators.size());
  Integrator integrator(ctx, control, cal.command, cal.basis, n, envs);
  auto d = Buffer<float>::from_host(ctx, {envs, m}, signals);
  integrator.update(d.data());
  integrator.update(d.data());
  return {download(ctx, integrator.hddm_commands(), size_t(envs) * n), download(ctx, integrator.tt_commands(), size_t(envs) * 2)};
}
std::vector<float> random_signals(int count, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal(0.f, 0.05f);
  std::vector<float> signals(static_cast<size_t>(count));
  for (float& v : signals) v = normal(rng);
  return signals;
}

// control.linear_math: bf16 is the fp32 integrator on the command matrix rounded to bfloat16: on the CPU bit for bit,
// and not the unrounded matrix's commands.
TEST(ClosedLoop, Bf16CommandMatrixIsTheRoundedMatrixOnTheCpu) {
  auto cpu = testing::cpu_context();
  SystemConfig c = small_config();
  c.control.delay_frames = 1;
  Calibration cal = testing::calibrate(*cpu, c), rounded = cal;
  for (Eigen::Index i = 0; i < rounded.command.cmat.size(); ++i) {
    double& v = rounded.command.cmat.data()[i];
    v = from_bfloat16(to_bfloat16(float(v)));
  }
  const int envs = 2;
  const auto signals = random_signals(int(cal.imat.matrix.rows()) * envs, 7);
  ControlConfig bf16 = c.control;
  bf16.linear_math = "bf16";
  const Commands got = two_updates(*cpu, bf16, cal, signals, envs);
  EXPECT_EQ(got.hddm, two_updates(*cpu, c.control, rounded, signals, envs).hddm);
  EXPECT_EQ(got.tt, two_updates(*cpu, c.control, rounded, signals, envs).tt);
  EXPECT_NE(got.hddm, two_updates(*cpu, c.control, cal, signals, envs).hddm);
  c.control.linear_math = "fp16";
  try {
    Integrator refused(*cpu, c.control, cal.command, cal.basis, int(cal.valid_actuators.size()), 1);
    ADD_FAILURE() << "control.linear_math: fp16 was taken";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("control.linear_math = fp16"), std::string::npos) << e.what();
  }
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
void expect_reconstruct_beside_equals_in_order(const Context& ctx, const char* linear_math = "fp32") {
  auto cpu = testing::cpu_context();
  SystemConfig c = small_config();
  c.control.linear_math = linear_math;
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
  expect_reconstruct_beside_equals_in_order(*gpu, "bf16");
}

TEST(ClosedLoopParity, InteractionMatrixAndUpdateMatchCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  SystemConfig c = small_config();
  Calibration on_cpu = testing::calibrate(*cpu, c), on_gpu = testing::calibrate(*gpu, c);
  ASSERT_EQ(on_gpu.valid_actuators, on_cpu.valid_actuators);
  const double scale = on_cpu.imat.matrix.cwiseAbs().maxCoeff();
  EXPECT_LT((on_gpu.imat.matrix - on_cpu.imat.matrix).cwiseAbs().maxCoeff(), 1e-4 * scale);
  // Two updates of 3 envs from the same signals and the same command matrix, fp32 and bf16 (the GPU's bf16 matrix against
  // the CPU's rounded floats), the long-row product of kernels/row_major_gemv.h whichever STREHL_LONG_ROW_GEMV says.
  const int m = int(on_cpu.imat.matrix.rows()), envs = 3;
  const auto signals = random_signals(m * envs, 3);
  c.control.delay_frames = 1;
  for (const char* math : {"fp32", "bf16"}) {
    c.control.linear_math = math;
    const Commands want = two_updates(*cpu, c.control, on_cpu, signals, envs), got = two_updates(*gpu, c.control, on_cpu, signals, envs);
    EXPECT_LT(testing::relative_l2(got.hddm, want.hddm), 1e-5) << math;
    EXPECT_LT(testing::relative_l2(got.tt, want.tt), 1e-5) << math;
  }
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
