// Physics of the optics against theory (SPEC.md section 7): flux and noise, pyramid symmetry and
// tilt response, Strehl of known residuals, long-exposure definition, mirror geometry.
#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>

#include "engine/config/config_io.h"
#include "engine/optics/deformable_mirror.h"
#include "engine/optics/pupil.h"
#include "engine/optics/pyramid_wfs.h"
#include "engine/optics/science_camera.h"
#include "engine/optics/tip_tilt_stage.h"
#include "tests/test_inputs.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

using testing::small_config;

std::vector<float> crop(const std::vector<float>& image, int width, int x0, int y0, int size) {
  std::vector<float> out;
  for (int y = 0; y < size; ++y)
    for (int x = 0; x < size; ++x) out.push_back(image[(y0 + y) * width + x0 + x]);
  return out;
}

std::vector<float> flip(const std::vector<float>& a, int size, bool fx, bool fy) {
  std::vector<float> out(a.size());
  for (int y = 0; y < size; ++y)
    for (int x = 0; x < size; ++x) out[y * size + x] = a[(fy ? size - 1 - y : y) * size + (fx ? size - 1 - x : x)];
  return out;
}

// OPD (um) of a tilt of `lambda_over_d` at `wavelength_um` along x over a P-pixel pupil.
std::vector<float> tilt_opd(int P, double lambda_over_d, double wavelength_um, int envs = 1) {
  std::vector<float> opd(size_t(envs) * P * P);
  for (int e = 0; e < envs; ++e)
    for (int y = 0; y < P; ++y)
      for (int x = 0; x < P; ++x) opd[(size_t(e) * P + y) * P + x] = float(lambda_over_d * wavelength_um * (x - 0.5 * (P - 1)) / P);
  return opd;
}

TEST(Flux, PhotonsPerFrameFromMagnitude) {
  SystemConfig c;  // the paper system
  c.wfs.magnitude = 0;
  EXPECT_NEAR(photons_per_frame(c.wfs, c.telescope, 1e-3) / 1.2567e8, 1.0, 2e-4);
  c.wfs.magnitude = 9;
  EXPECT_NEAR(photons_per_frame(c.wfs, c.telescope, 1e-3) / 3.157e4, 1.0, 2e-4);
}

TEST(Flux, ImageHoldsExactPhotonBudgetBeforeNoise) {
  auto ctx = testing::cpu_context();
  SystemConfig c = small_config();
  c.wfs.propagation = "full";  // the whole camera image (pruned keeps only the pupil images)
  Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
  PyramidWfs wfs(*ctx, c.wfs, c.telescope, pupil, 1, c.loop.frame_s, 1);
  auto opd = Buffer<float>::from_host(*ctx, {1, 64, 64}, tilt_opd(64, 0.3, 0.85));
  wfs.sense(opd.data(), 3, true);
  std::vector<float> clean(wfs.camera_px() * wfs.camera_px());
  ctx->copy_to_host(clean.data(), wfs.image(), clean.size() * sizeof(float));
  double total = std::accumulate(clean.begin(), clean.end(), 0.0);
  EXPECT_NEAR(total / wfs.photons(), 1.0, 1e-5);
}

TEST(Noise, PixelVarianceIsMeanPlusReadNoiseSquared) {
  auto ctx = testing::cpu_context();
  SystemConfig c = small_config();
  c.wfs.magnitude = 2;  // tens to thousands of photons per pixel
  Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
  PyramidWfs wfs(*ctx, c.wfs, c.telescope, pupil, 1, c.loop.frame_s, 11);
  auto opd = Buffer<float>::zeros(*ctx, {1, 64, 64});
  const int C = wfs.camera_px(), frames = 400;
  std::vector<double> sum(C * C, 0), sum2(C * C, 0);
  std::vector<float> mean(C * C), frame(C * C);
  for (int f = 0; f < frames; ++f) {
    wfs.sense(opd.data(), f, true);
    ctx->copy_to_host(frame.data(), wfs.noisy_image(), frame.size() * sizeof(float));
    for (int i = 0; i < C * C; ++i) {
      sum[i] += frame[i];
      sum2[i] += double(frame[i]) * frame[i];
    }
  }
  ctx->copy_to_host(mean.data(), wfs.image(), mean.size() * sizeof(float));
  // Pool pixels in bins of expected variance so that the check has a small statistical error.
  double measured = 0, expected = 0, mean_bias = 0;
  for (int i = 0; i < C * C; ++i) {
    double m = sum[i] / frames, v = sum2[i] / frames - m * m;
    measured += v * frames / (frames - 1);
    expected += mean[i] + 9.0;
    mean_bias += m - mean[i];
  }
  EXPECT_NEAR(measured / expected, 1.0, 0.01);
  EXPECT_NEAR(mean_bias / (C * C), 0.0, 0.05);
}

TEST(Pyramid, FlatWavefrontPupilImagesAreMirrorImages) {
  auto ctx = testing::cpu_context();
  SystemConfig c = small_config();
  Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
  PyramidWfs wfs(*ctx, c.wfs, c.telescope, pupil, 1, c.loop.frame_s, 1);
  auto opd = Buffer<float>::zeros(*ctx, {1, 64, 64});
  wfs.sense(opd.data(), 0, false);
  const int C = wfs.camera_px(), S = c.wfs.subapertures;
  std::vector<float> image(C * C);
  ctx->copy_to_host(image.data(), wfs.image(), image.size() * sizeof(float));
  std::vector<std::vector<float>> pupils;
  for (int q = 0; q < 4; ++q) {
    auto [x0, y0] = wfs.pupil_image_origin(q);
    pupils.push_back(crop(image, C, x0, y0, S));
  }
  EXPECT_LT(testing::relative_l2(flip(pupils[0], S, true, false), pupils[1]), 1e-5);
  EXPECT_LT(testing::relative_l2(flip(pupils[0], S, false, true), pupils[2]), 1e-5);
  EXPECT_LT(testing::relative_l2(flip(pupils[0], S, true, true), pupils[3]), 1e-5);
  // ... and not trivially: the pupil image is not itself symmetric about its own centre row... it is
  // lit (flux lands in the pupils) and non-uniform (diffraction at the edges).
  double lit = std::accumulate(pupils[0].begin(), pupils[0].end(), 0.0) * 4 / wfs.photons();
  EXPECT_GT(lit, 0.3);
  EXPECT_LT(lit, 0.95);
}

TEST(Pyramid, TiltResponseLinearThenSaturated) {
  auto ctx = testing::cpu_context();
  SystemConfig c = small_config();
  Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
  const std::vector<double> tilts = {0.02, 0.05, 0.1, 0.5, 0.75, 1.0};
  const int envs = int(tilts.size());
  PyramidWfs wfs(*ctx, c.wfs, c.telescope, pupil, envs, c.loop.frame_s, 1);
  std::vector<float> opd;
  for (double t : tilts) {
    auto one = tilt_opd(64, t, c.wfs.wavelength_um);
    opd.insert(opd.end(), one.begin(), one.end());
  }
  auto d_opd = Buffer<float>::from_host(*ctx, {envs, 64, 64}, opd);
  wfs.sense(d_opd.data(), 0, false);
  const int n = wfs.measurement_count(), v = wfs.valid_per_pupil();
  std::vector<float> s(size_t(envs) * n);
  ctx->copy_to_host(s.data(), wfs.measurement(), s.size() * sizeof(float));
  // x slope: left pupils (A, C) minus right pupils (B, D), averaged over valid pixels.
  std::vector<double> sx(envs);
  for (int e = 0; e < envs; ++e) {
    double acc = 0;
    for (int i = 0; i < v; ++i) {
      const float* m = &s[size_t(e) * n];
      acc += m[i] + m[2 * v + i] - m[v + i] - m[3 * v + i];
    }
    sx[e] = std::fabs(acc / v);
  }
  double gain_small = sx[0] / tilts[0];
  EXPECT_NEAR(sx[1] / tilts[1] / gain_small, 1.0, 0.05) << "linear at 0.05 lambda/D";
  EXPECT_NEAR(sx[2] / tilts[2] / gain_small, 1.0, 0.10) << "linear to ~0.1 lambda/D";
  EXPECT_LT(sx[5] / tilts[5], 0.5 * gain_small) << "compressed at 1 lambda/D";
  EXPECT_NEAR(sx[5] / sx[4], 1.0, 0.15) << "saturated between 0.75 and 1 lambda/D";
}

TEST(Pyramid, PaperGeometry) {
  auto ctx = testing::cpu_context();
  SystemConfig c;  // built-in paper system
  Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
  PyramidWfs wfs(*ctx, c.wfs, c.telescope, pupil, 1, c.loop.frame_s, 1);
  EXPECT_EQ(wfs.camera_px(), 256);
  EXPECT_EQ(wfs.binning(), 8);
  EXPECT_EQ(wfs.field_stop_radius_px(), 260);
  EXPECT_NEAR(wfs.focal_px_per_lambda_over_d(), 4.571, 1e-3);
  // Pupil images centred at 128 -+ 56 (their 56 px span is [44, 100) and [156, 212)).
  EXPECT_EQ(wfs.pupil_image_origin(0), std::make_pair(44, 44));
  EXPECT_EQ(wfs.pupil_image_origin(3), std::make_pair(156, 156));
  EXPECT_NEAR(wfs.valid_per_pupil(), 2484, 12);
}

TEST(Strehl, FlatWavefrontIsExactlyOne) {
  auto ctx = testing::cpu_context();
  SystemConfig c = small_config();
  Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
  ScienceCamera cam(*ctx, c.science, pupil, 1);
  auto opd = Buffer<float>::zeros(*ctx, {1, 64, 64});
  cam.expose(opd.data());
  cam.expose(opd.data());
  EXPECT_NEAR(cam.short_exposure_strehl_host()[0], 1.0, 1e-6);
  EXPECT_NEAR(cam.long_exposure_strehl_host()[0], 1.0, 1e-6);
}

TEST(Strehl, RandomResidualMatchesMarechal) {
  auto ctx = testing::cpu_context();
  TelescopeConfig t;
  const int P = 256;
  Pupil pupil(*ctx, t, P);
  ScienceConfig sc;
  ScienceCamera cam(*ctx, sc, pupil, 1);
  // White Gaussian phase of sigma = 0.3 rad at 1.6 um, piston removed over the pupil.
  std::mt19937 rng(5);
  std::normal_distribution<double> normal(0, 0.3);
  std::vector<double> phase(P * P, 0);
  double mean = 0;
  for (int i = 0; i < P * P; ++i)
    if (pupil.host_mask()[i] > 0) mean += (phase[i] = normal(rng));
  mean /= pupil.valid_count();
  double var = 0;
  std::vector<float> opd(P * P, 0);
  for (int i = 0; i < P * P; ++i)
    if (pupil.host_mask()[i] > 0) {
      var += (phase[i] - mean) * (phase[i] - mean);
      opd[i] = float((phase[i] - mean) * 1.6 / (2 * M_PI));
    }
  var /= pupil.valid_count();
  auto d_opd = Buffer<float>::from_host(*ctx, {1, P, P}, opd);
  cam.expose(d_opd.data());
  EXPECT_NEAR(cam.short_exposure_strehl_host()[0] / std::exp(-var), 1.0, 0.01);
  EXPECT_NEAR(std::exp(-var), 0.914, 0.01);
}

TEST(Strehl, LongExposureIsPeakOfSummedPsfNotMeanOfShortExposures) {
  auto ctx = testing::cpu_context();
  SystemConfig c = small_config();
  Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
  ScienceCamera cam(*ctx, c.science, pupil, 1);
  // Two frames tilted by +-1.5 lambda/D: each SE SR ~ 1, their sum has two separated peaks.
  std::vector<float> a = tilt_opd(64, 1.5, c.science.wavelength_um), b = tilt_opd(64, -1.5, c.science.wavelength_um);
  auto da = Buffer<float>::from_host(*ctx, {1, 64, 64}, a), db = Buffer<float>::from_host(*ctx, {1, 64, 64}, b);
  cam.expose(da.data());
  auto psf1 = cam.centred_psf(0, false);
  double se1 = cam.short_exposure_strehl_host()[0];
  cam.expose(db.data());
  auto psf2 = cam.centred_psf(0, false);
  double se2 = cam.short_exposure_strehl_host()[0];
  double le_ref = 0;
  for (size_t i = 0; i < psf1.size(); ++i) le_ref = std::max(le_ref, 0.5 * (double(psf1[i]) + psf2[i]));
  double le = cam.long_exposure_strehl_host()[0];
  EXPECT_NEAR(le, le_ref, 1e-6);
  EXPECT_LT(le, 0.7 * 0.5 * (se1 + se2));
  cam.reset_long_exposure();
  cam.expose(da.data());
  EXPECT_NEAR(cam.long_exposure_strehl_host()[0], se1, 1e-6);
}

TEST(Strehl, WindowByMatrixFourierTransformEqualsFftPixels) {
  auto ctx = testing::cpu_context();
  SystemConfig c = small_config();
  Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
  ScienceConfig windowed = c.science;
  windowed.window_px = 24;
  ScienceCamera full(*ctx, c.science, pupil, 2), window(*ctx, windowed, pupil, 2);
  const int N = full.fft_size(), W = windowed.window_px;
  for (double t : {0.3, -0.8}) {  // two frames with the peak off-centre but inside the window
    std::vector<float> opd = tilt_opd(64, t, c.science.wavelength_um, 2);
    for (size_t i = 0; i < opd.size(); ++i) opd[i] += float(0.04 * std::sin(0.37 * i) * std::cos(0.011 * i));
    auto d = Buffer<float>::from_host(*ctx, {2, 64, 64}, opd);
    full.expose(d.data());
    window.expose(d.data());
  }
  for (bool le : {false, true}) {
    auto a = full.centred_psf(1, le), b = window.centred_psf(1, le);
    std::vector<float> crop_a;
    for (int y = 0; y < W; ++y)
      for (int x = 0; x < W; ++x) crop_a.push_back(a[size_t(y + N / 2 - W / 2) * N + x + N / 2 - W / 2]);
    EXPECT_LT(testing::relative_l2(b, crop_a), 1e-5) << (le ? "long" : "short") << " exposure";
  }
  EXPECT_NEAR(window.short_exposure_strehl_host()[0], full.short_exposure_strehl_host()[0], 1e-5);
  EXPECT_NEAR(window.long_exposure_strehl_host()[1], full.long_exposure_strehl_host()[1], 1e-5);
  EXPECT_EQ(window.psf_size(), W);
}

TEST(Mirror, GaussianInfluenceAndPaperGeometry) {
  auto ctx = testing::cpu_context();
  SystemConfig c;
  Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
  DeformableMirror dm(*ctx, c.dm, pupil);
  EXPECT_NEAR(dm.pitch_px(), 448.0 / 39, 1e-12);
  EXPECT_NEAR(dm.sigma_px() / dm.pitch_px(), 0.6444, 1e-4);
  // Geometric candidates: 1356 inside (19.5 + 1.44) pitches and outside the obstruction.
  EXPECT_NEAR(dm.actuator_count(), 1356, 8);
  // One volt on one actuator: the OPD peaks at 0.01 um and is 0.3 of that one pitch away.
  std::vector<float> cmd(dm.actuator_count(), 0.f);
  int centre_act = -1;
  for (int a = 0; a < dm.actuator_count(); ++a)
    if (dm.actuators()[a].grid_x == 10 && dm.actuators()[a].grid_y == 20) centre_act = a;
  ASSERT_GE(centre_act, 0);
  cmd[centre_act] = 1.f;
  auto d_cmd = Buffer<float>::from_host(*ctx, {1, dm.actuator_count()}, cmd);
  auto opd = Buffer<float>::zeros(*ctx, {1, 448, 448});
  dm.add_opd(d_cmd.data(), 1, opd.data());
  auto h = opd.download();
  const Actuator& act = dm.actuators()[centre_act];
  double peak = *std::max_element(h.begin(), h.end());
  EXPECT_NEAR(peak, 0.01, 0.0002);  // the nearest pixel is within 0.71 px of the actuator
  EXPECT_NEAR(dm.influence(centre_act, int(std::round(act.x_px + dm.pitch_px())), int(std::round(act.y_px))) / 0.01, 0.3, 0.02);
  EXPECT_EQ(dm.influence(centre_act, 0, 0), 0.0);
}

TEST(Mirror, BatchedShapesEqualOneEnvironmentAtATime) {
  auto ctx = testing::cpu_context();
  SystemConfig c = small_config();
  Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
  DeformableMirror dm(*ctx, c.dm, pupil);
  const int envs = 11, n = dm.actuator_count(), P = c.pupil.pixels;  // crosses the 8-env thread groups
  std::vector<float> cmd(size_t(envs) * n);
  for (size_t i = 0; i < cmd.size(); ++i) cmd[i] = float(std::sin(0.7 * i) * 20);
  auto d_cmd = Buffer<float>::from_host(*ctx, {envs, n}, cmd);
  auto batched = Buffer<float>::zeros(*ctx, {envs, P, P});
  dm.add_opd(d_cmd.data(), envs, batched.data());
  auto all = batched.download();
  for (int e = 0; e < envs; ++e) {
    std::vector<float> one_cmd(cmd.begin() + size_t(e) * n, cmd.begin() + size_t(e + 1) * n);
    auto d_one = Buffer<float>::from_host(*ctx, {1, n}, one_cmd);
    auto one = Buffer<float>::zeros(*ctx, {1, P, P});
    dm.add_opd(d_one.data(), 1, one.data());
    EXPECT_EQ(one.download(), std::vector<float>(all.begin() + size_t(e) * P * P, all.begin() + size_t(e + 1) * P * P));
  }
}

TEST(Mirror, TipTiltVoltIsHalfMilliarcsec) {
  auto ctx = testing::cpu_context();
  SystemConfig c;
  Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
  TipTiltStage tt(*ctx, c.dm.tt_arcsec_per_volt, pupil);
  // 1 V: 0.5 mas of tilt = 8 m x 2.424e-9 rad = 19.4 nm peak to valley across the pupil.
  double ptv = tt.opd_per_volt(0, 447, 224) - tt.opd_per_volt(0, 0, 224);
  EXPECT_NEAR(ptv * 448 / 447, 0.0194, 0.0001);
  auto cmd = Buffer<float>::from_host(*ctx, {1, 2}, {0.f, 2.f});
  auto opd = Buffer<float>::zeros(*ctx, {1, 448, 448});
  tt.add_opd(cmd.data(), 1, opd.data());
  auto h = opd.download();
  EXPECT_NEAR(h[447 * 448 + 224] - h[0 * 448 + 224], 2 * 0.0194 * 447 / 448, 2e-5);
}

}  // namespace
}  // namespace strehl
