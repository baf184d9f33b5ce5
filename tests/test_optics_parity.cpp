// CPU vs GPU on the same inputs for every optics kernel: mirrors, pyramid WFS (noise-free and with
// noise), science camera, and whole environment frames. Skipped where there is no GPU.
#include <cmath>
#include <random>

#include "engine/ao_env.h"
#include "engine/config/config_io.h"
#include "tests/test_inputs.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

using testing::small_config;

using testing::test_phase;

using testing::download;

TEST(OpticsParity, MirrorsAddTheSameOpd) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  SystemConfig c;  // paper HDDM
  const int envs = 3, P = c.pupil.pixels;
  std::vector<float> result[2];
  int i = 0;
  for (const Context* ctx : {cpu.get(), gpu.get()}) {
    Pupil pupil(*ctx, c.telescope, P);
    DeformableMirror dm(*ctx, c.dm, pupil);
    TipTiltStage tt(*ctx, c.dm.tt_arcsec_per_volt, pupil);
    std::mt19937 rng(3);
    std::normal_distribution<float> volts(0, 10);
    std::vector<float> cmd(size_t(envs) * dm.actuator_count()), tcmd(envs * 2);
    for (auto& v : cmd) v = volts(rng);
    for (auto& v : tcmd) v = volts(rng);
    auto d_cmd = Buffer<float>::from_host(*ctx, {envs, dm.actuator_count()}, cmd);
    auto d_tt = Buffer<float>::from_host(*ctx, {envs, 2}, tcmd);
    auto opd = Buffer<float>::zeros(*ctx, {envs, P, P});
    dm.add_opd(d_cmd.data(), envs, opd.data());
    tt.add_opd(d_tt.data(), envs, opd.data());
    result[i++] = opd.download();
  }
  EXPECT_LT(testing::relative_l2(result[1], result[0]), testing::kParityFp32);
}

void expect_wfs_parity(const SystemConfig& c, int envs) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  const int P = c.pupil.pixels;
  auto phase = test_phase(envs, P, 9, 0.1);
  std::vector<float> image[2], noisy[2], meas[2];
  int i = 0;
  for (const Context* ctx : {cpu.get(), gpu.get()}) {
    Pupil pupil(*ctx, c.telescope, P);
    PyramidWfs wfs(*ctx, c.wfs, c.telescope, pupil, envs, c.loop.frame_s, 77);
    auto opd = Buffer<float>::from_host(*ctx, {envs, P, P}, phase);
    wfs.sense(opd.data(), 0, false);
    meas[i] = download(*ctx, wfs.measurement(), size_t(envs) * wfs.measurement_count());
    wfs.sense(opd.data(), 5, true);
    image[i] = download(*ctx, wfs.image(), size_t(envs) * wfs.camera_px() * wfs.camera_px());
    noisy[i] = download(*ctx, wfs.noisy_image(), image[i].size());
    ++i;
  }
  EXPECT_LT(testing::relative_l2(image[1], image[0]), testing::kParityPipeline);
  EXPECT_LT(testing::relative_l2(meas[1], meas[0]), testing::kParityPipeline);
  // Same noise streams: the Poisson integer may differ only where the mean itself differs by rounding.
  size_t differ = 0;
  for (size_t k = 0; k < noisy[0].size(); ++k) differ += std::fabs(noisy[1][k] - noisy[0][k]) > 1e-2 * (1 + std::fabs(noisy[0][k]));
  EXPECT_LE(differ, noisy[0].size() / 1000) << differ << " noisy pixels differ";
}

TEST(OpticsParity, PyramidSmallSystem) { expect_wfs_parity(small_config(), 4); }
TEST(OpticsParity, PyramidPaperSystem) { expect_wfs_parity(SystemConfig{}, 2); }

TEST(OpticsParity, PyramidModulatedCornerApex) {
  SystemConfig c = small_config();
  c.wfs.modulation_lambda_over_d = 3;
  c.wfs.modulation_points = 12;
  c.wfs.apex = "corner";
  expect_wfs_parity(c, 2);
}

void expect_science_parity(int window_px) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  SystemConfig c;
  c.science.window_px = window_px;
  const int envs = 2, P = c.pupil.pixels;
  std::vector<float> psf[2], se[2], le[2];
  int i = 0;
  for (const Context* ctx : {cpu.get(), gpu.get()}) {
    Pupil pupil(*ctx, c.telescope, P);
    ScienceCamera cam(*ctx, c.science, pupil, envs);
    for (unsigned f = 0; f < 3; ++f) {
      auto opd = Buffer<float>::from_host(*ctx, {envs, P, P}, test_phase(envs, P, 20 + f, 0.05));
      cam.expose(opd.data());
    }
    psf[i] = cam.centred_psf(1, true);
    se[i] = cam.short_exposure_strehl_host();
    le[i] = cam.long_exposure_strehl_host();
    ++i;
  }
  EXPECT_LT(testing::relative_l2(psf[1], psf[0]), testing::kParityPipeline);
  EXPECT_LT(testing::relative_l2(se[1], se[0]), testing::kParityPipeline);
  EXPECT_LT(testing::relative_l2(le[1], le[0]), testing::kParityPipeline);
}

TEST(OpticsParity, ScienceCameraFft) { expect_science_parity(0); }
TEST(OpticsParity, ScienceCameraWindow) { expect_science_parity(64); }

TEST(OpticsParity, EnvironmentFrames) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  SystemConfig c = small_config();
  const int envs = 3, P = c.pupil.pixels;
  std::vector<float> residual[2], le[2], meas[2];
  int i = 0;
  for (const Context* ctx : {cpu.get(), gpu.get()}) {
    AoEnv env(*ctx, c, envs);
    for (int f = 0; f < 10; ++f) env.step(nullptr, nullptr);
    residual[i] = download(*ctx, env.residual_opd(), size_t(envs) * P * P);
    meas[i] = download(*ctx, env.wfs().measurement(), size_t(envs) * env.wfs().measurement_count());
    le[i] = env.science().long_exposure_strehl_host();
    ++i;
  }
  EXPECT_LT(testing::relative_l2(residual[1], residual[0]), testing::kParityPipeline);
  EXPECT_LT(testing::relative_l2(le[1], le[0]), testing::kParityPipeline);
  // Noisy signals: same noise streams, so they agree to the noise-free tolerance but for rare
  // Poisson draws at a rounding boundary.
  EXPECT_LT(testing::relative_l2(meas[1], meas[0]), 1e-2);
}

}  // namespace
}  // namespace strehl

namespace strehl {
namespace {

// The captured frame graph replays exactly the kernels of a direct frame: same results bitwise,
// and new noise on every replay (the noise key is a device counter).
TEST(GraphParity, ReplayEqualsDirectLaunches) {
  STREHL_GPU_OR_SKIP(gpu);
  SystemConfig c = small_config();
  const int envs = 2, P = c.pupil.pixels;
  std::vector<float> residual[2], meas[2], le[2];
  for (int g = 0; g < 2; ++g) {
    AoEnv env(*gpu, c, envs);
    env.set_use_graphs(g == 1);
    std::vector<float> previous;
    for (int f = 0; f < 6; ++f) {
      env.step(nullptr, nullptr);
      auto m = download(*gpu, env.wfs().measurement(), size_t(envs) * env.wfs().measurement_count());
      if (!previous.empty()) EXPECT_NE(m, previous) << "frame " << f << " repeated the last frame's signals";
      previous = m;
    }
    residual[g] = download(*gpu, env.residual_opd(), size_t(envs) * P * P);
    meas[g] = previous;
    le[g] = env.science().long_exposure_strehl_host();
  }
  EXPECT_EQ(residual[1], residual[0]);
  EXPECT_EQ(meas[1], meas[0]);
  EXPECT_EQ(le[1], le[0]);
}

}  // namespace
}  // namespace strehl
