// Atmosphere against theory (SPEC.md section 7, physics.md section 7.1): von Karman numbers, r0
// bookkeeping, the structure function of extruded screens, frozen flow bit-for-bit, seeds per env,
// and CPU-vs-GPU parity.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "engine/atmosphere/atmosphere.h"
#include "engine/atmosphere/extrusion.h"
#include "engine/atmosphere/von_karman.h"
#include "engine/core/buffer.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

constexpr double kPi = 3.14159265358979323846;

AtmosphereConfig one_layer(double r0_m, double L0_m, double speed_mps, double direction_deg) {
  AtmosphereConfig cfg;
  cfg.r0_m = r0_m;
  cfg.L0_m = L0_m;
  cfg.layers = {LayerConfig{1.0, 0.0, speed_mps, direction_deg}};
  return cfg;
}

std::vector<float> download(const Context& ctx, const float* device, size_t count) {
  std::vector<float> host(count);
  ctx.copy_to_host(host.data(), device, count * sizeof(float));
  return host;
}

std::vector<float> opd_of(const Context& ctx, const Atmosphere& atmosphere) {
  const int P = atmosphere.pupil_px();
  auto out = Buffer<float>::zeros(ctx, {atmosphere.envs(), P, P});
  atmosphere.add_opd(out.data());
  return out.download();
}

// ---- von Karman formulas ----

TEST(AtmosphereTheory, ConstantsMatchTheirGammaExpressions) {
  const double k1 = 2 * std::tgamma(11.0 / 6) * std::pow(2.0, -5.0 / 6) * std::pow(kPi, -8.0 / 3) *
                    std::pow(24.0 / 5 * std::tgamma(6.0 / 5), 5.0 / 6);
  const double k2 = std::tgamma(5.0 / 6) * std::pow(2.0, -1.0 / 6);
  EXPECT_NEAR(kVonKarmanK1, k1, 1e-14);
  EXPECT_NEAR(kVonKarmanK2, k2, 1e-14);
  EXPECT_NEAR(kVonKarmanK1, 0.171661, 1e-6);
  EXPECT_NEAR(kVonKarmanK2, 1.005635, 1e-6);
}

TEST(AtmosphereTheory, StructureFunctionSpecNumbers) {
  // SPEC section 7: r0 0.16 m, L0 30 m, rad^2 at 500 nm (given to 4 digits).
  const double r[] = {0.05, 0.1, 0.2, 0.5, 1, 2, 4, 8};
  const double expected[] = {0.816, 2.448, 7.196, 28.59, 76.76, 190.3, 414.1, 733.7};
  for (int i = 0; i < 8; ++i)
    EXPECT_NEAR(von_karman_structure_function(r[i], 0.16, 30.0), expected[i], 5e-4 * expected[i]) << "r = " << r[i];
  const double kolmogorov[] = {0.990, 3.143, 9.979, 45.96, 145.9, 463.2, 1471, 4669};
  for (int i = 0; i < 8; ++i)
    EXPECT_NEAR(kolmogorov_structure_function(r[i], 0.16), kolmogorov[i], 5e-4 * kolmogorov[i]) << "r = " << r[i];
  EXPECT_EQ(von_karman_structure_function(0.0, 0.16, 30.0), 0.0);
}

TEST(AtmosphereTheory, StructureFunctionLimitsAndBranches) {
  // r << L0: Kolmogorov with its exact constant 2 ((24/5) Gamma(6/5))^(5/6) = 6.8839 (6.88 rounded),
  // less the first von Karman correction ~ (r/L0)^(1/3) (here ~1e-3).
  const double kolmogorov_constant = 2 * std::pow(24.0 / 5 * std::tgamma(6.0 / 5), 5.0 / 6);
  const double tiny = von_karman_structure_function(1e-9, 0.16, 30.0) / (kolmogorov_constant * std::pow(1e-9 / 0.16, 5.0 / 3));
  EXPECT_NEAR(tiny, 1.0, 2e-3);
  EXPECT_LT(tiny, 1.0);
  // D ~ r^(5/3) as r -> 0: no cancellation in the small-argument branch.
  const double slope = von_karman_structure_function(2e-12, 1, 30) / von_karman_structure_function(1e-12, 1, 30);
  EXPECT_NEAR(slope, std::pow(2.0, 5.0 / 3.0), 1e-3);
  EXPECT_GT(von_karman_structure_function(1e-30, 1, 30), 0.0);
  // r >> L0: D saturates at k1 k2 (L0/r0)^(5/3) = 1060 rad^2, twice the phase variance. The variance
  // from the PSD, 2 pi 0.0229 (3/5) (L0/r0)^(5/3) = 530 rad^2, agrees (0.0229 is rounded: 1e-3).
  // (physics.md 2.4 and 7.1.6 call 1060 rad^2 the variance: it is D(infinity) = 2 sigma^2.)
  const double saturation = von_karman_structure_function(1e4, 0.16, 30.0);
  EXPECT_NEAR(saturation, kVonKarmanK1 * kVonKarmanK2 * std::pow(30 / 0.16, 5.0 / 3), 1e-9 * saturation);
  EXPECT_NEAR(saturation, 1060.3, 0.5);
  EXPECT_NEAR(0.5 * saturation / (2 * kPi * 0.0229 * 0.6 * std::pow(30 / 0.16, 5.0 / 3)), 1.0, 1e-3);
  // Continuity where the small-argument series hands over to std::cyl_bessel_k (2 pi r / L0 = 2).
  const double r_switch = 2.0 * 30.0 / (2 * kPi);
  const double below = von_karman_structure_function(r_switch * (1 - 1e-12), 0.16, 30.0);
  const double above = von_karman_structure_function(r_switch * (1 + 1e-12), 0.16, 30.0);
  EXPECT_NEAR(below / above, 1.0, 1e-11);
  // Increasing across both branches, up to where it saturates in double precision.
  double previous = 0.0;
  for (double r = 1e-3; r < 100; r *= 1.05) {
    const double d = von_karman_structure_function(r, 0.16, 30.0);
    EXPECT_GT(d, previous) << "r = " << r;
    previous = d;
  }
}

TEST(AtmosphereTheory, PowerSpectrum) {
  EXPECT_NEAR(von_karman_psd(0.0, 0.16, 30.0), 0.0229 * std::pow(0.16, -5.0 / 3) * std::pow(30.0, 11.0 / 3), 1e-6);
  // f >> 1/L0: the Kolmogorov power law 0.0229 r0^(-5/3) f^(-11/3).
  const double f = 100.0;
  EXPECT_NEAR(von_karman_psd(f, 0.16, 30.0) / (0.0229 * std::pow(0.16, -5.0 / 3) * std::pow(f, -11.0 / 3)), 1.0, 1e-5);
}

TEST(AtmosphereTheory, R0ScalesWithWavelength) {
  EXPECT_NEAR(r0_at_wavelength(0.16, 0.85), 0.3025, 5e-5);
  EXPECT_NEAR(r0_at_wavelength(0.16, 1.6), 0.6461, 5e-5);
  EXPECT_NEAR(r0_at_wavelength(0.08, 0.85), 0.151, 5e-4);
  EXPECT_NEAR(r0_at_wavelength(0.12, 0.85), 0.227, 5e-4);
  EXPECT_NEAR(r0_at_wavelength(0.08, 1.6), 0.323, 5e-4);
  EXPECT_NEAR(r0_at_wavelength(0.12, 1.6), 0.485, 5e-4);
  EXPECT_DOUBLE_EQ(r0_at_wavelength(0.16, 0.5), 0.16);
}

TEST(AtmosphereTheory, LayerSplit) {
  const auto r0 = layer_r0(0.16, {0.50, 0.35, 0.15});
  ASSERT_EQ(r0.size(), 3u);
  EXPECT_NEAR(r0[0], 0.2425, 5e-5);
  EXPECT_NEAR(r0[1], 0.3004, 5e-5);
  EXPECT_NEAR(r0[2], 0.4994, 5e-5);
  // Fractions are renormalised.
  const auto doubled = layer_r0(0.16, {1.0, 0.7, 0.3});
  for (int l = 0; l < 3; ++l) EXPECT_NEAR(doubled[l], r0[l], 1e-12);
  // The layers' structure functions add up to the total one.
  for (double r : {0.05, 0.5, 5.0}) {
    double sum = 0;
    for (double r0_layer : r0) sum += von_karman_structure_function(r, r0_layer, 30.0);
    EXPECT_NEAR(sum / von_karman_structure_function(r, 0.16, 30.0), 1.0, 1e-12);
  }
  EXPECT_THROW(layer_r0(0.16, {0.5, -0.1}), Error);
  // The atmosphere uses the same split, and amplitude follows it.
  auto ctx = testing::cpu_context();
  AtmosphereConfig cfg;
  cfg.r0_m = 0.16;
  Atmosphere atmosphere(*ctx, cfg, 1, 16, 0.125, 1e-3, 1);
  ASSERT_EQ(atmosphere.layers(), 3);
  for (int l = 0; l < 3; ++l) EXPECT_NEAR(atmosphere.layer_r0_m(l), r0[l], 1e-12);
}

TEST(AtmosphereTheory, StencilSizes) {
  // physics.md 2.1: COMPASS's counter gives 946 points for n = 468, 937 for 464, 133 for 64.
  EXPECT_EQ(extrusion_stencil(468).size(), 946u);
  EXPECT_EQ(extrusion_stencil(464).size(), 937u);
  EXPECT_EQ(extrusion_stencil(64).size(), 133u);
  const auto stencil = extrusion_stencil(64);
  int full_column = 0;
  for (const auto& p : stencil) full_column += p.u == 63;
  EXPECT_EQ(full_column, 64);
}

// ---- extruded screens ----

// Mean squared differences at the given lags along x and along y over whole screens, in um^2.
struct StructureSums {
  std::vector<int> lags;
  std::vector<double> x, y;
  std::vector<int64_t> count;
  explicit StructureSums(std::vector<int> l) : lags(std::move(l)), x(lags.size()), y(lags.size()), count(lags.size()) {}
  void add(const std::vector<float>& screens, int envs, int n) {
    for (int e = 0; e < envs; ++e) {
      const float* s = screens.data() + size_t(e) * n * n;
      for (size_t i = 0; i < lags.size(); ++i) {
        const int lag = lags[i];
        double sx = 0, sy = 0;
        for (int along = 0; along + lag < n; ++along)
          for (int across = 0; across < n; ++across) {
            const double dx = double(s[across * n + along + lag]) - s[across * n + along];
            const double dy = double(s[(along + lag) * n + across]) - s[along * n + across];
            sx += dx * dx;
            sy += dy * dy;
          }
        x[i] += sx;
        y[i] += sy;
        count[i] += int64_t(n) * (n - lag);
      }
    }
  }
};

// Extruded screens of a 64-px pupil (n = 84 px, 10.5 m at 0.125 m/px, L0 30 m = 240 px) moving by
// 21 px per frame along one axis; D along x and y over whole screens, in rad^2 at 500 nm. Statistical
// error after 250 frames x 32 envs: ~0.4% at 2 px, ~0.9% at n/8, ~1.8% at n/2 (1 sigma). The stencil's
// own bias is largest along the extrusion at 2 px (-1.4 +- 0.3% in a 2000-frame run), ~0 elsewhere.
void check_structure_function(double direction_deg) {
  auto ctx = testing::cpu_context();
  const int P = 64, envs = 32, frames = 250;
  const double pixel = 0.125, r0 = 0.16, L0 = 30.0, frame_s = 1e-3;
  const double speed = 21 * pixel / frame_s;
  Atmosphere atmosphere(*ctx, one_layer(r0, L0, speed, direction_deg), envs, P, pixel, frame_s, 2024);
  const int n = atmosphere.screen_px();
  ASSERT_EQ(n, 84);
  // Every lag up to n/8, then a few up to n/2.
  StructureSums sums({1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 16, 21, 28, 35, 42});
  for (int f = 0; f < frames; ++f) {
    atmosphere.advance();
    sums.add(download(*ctx, atmosphere.screen(0), size_t(envs) * n * n), envs, n);
  }
  const double to_rad2 = std::pow(2 * kPi / 0.5, 2);
  for (size_t i = 0; i < sums.lags.size(); ++i) {
    const int lag = sums.lags[i];
    const double theory = von_karman_structure_function(lag * pixel, r0, L0);
    const double error_x = sums.x[i] / sums.count[i] * to_rad2 / theory - 1;
    const double error_y = sums.y[i] / sums.count[i] * to_rad2 / theory - 1;
    std::printf("  lag %2d px  D_vK %7.2f rad^2  along x %+5.2f%%  along y %+5.2f%%\n", lag, theory, 100 * error_x,
                100 * error_y);
    // SPEC: within 3% up to n/8, 15% at n/2 (applied to every lag beyond n/8).
    const double tolerance = lag <= n / 8 ? 0.03 : 0.15;
    EXPECT_LT(std::fabs(error_x), tolerance) << "along x, lag " << lag << " px";
    EXPECT_LT(std::fabs(error_y), tolerance) << "along y, lag " << lag << " px";
  }
}

// Towards +x: minus_x extrusions only. The other three pure directions are exact mirrors of it
// (FourDirectionsAreMirrorImages), so this covers the y stencil too.
TEST(AtmosphereScreens, StructureFunctionExtrudingAlongX) { check_structure_function(90.0); }
// Towards 30 deg: interleaved extrusions along x (10.5 px/frame) and y (18.2 px/frame).
TEST(AtmosphereScreens, StructureFunctionExtrudingAlongXAndY) { check_structure_function(30.0); }

// The same seed moving towards 90, 270, 0 and 180 deg gives the same screen seen rotated by 180 deg,
// transposed and anti-transposed, bit-for-bit: the four stencil layouts are consistent.
TEST(AtmosphereScreens, FourDirectionsAreMirrorImages) {
  auto ctx = testing::cpu_context();
  const int P = 20, envs = 2;
  const double pixel = 0.125, frame_s = 1e-3, speed = 1.7 * pixel / frame_s;
  std::vector<std::vector<float>> screens, opds;
  int n = 0;
  for (double direction : {90.0, 270.0, 0.0, 180.0}) {
    Atmosphere atmosphere(*ctx, one_layer(0.16, 30.0, speed, direction), envs, P, pixel, frame_s, 11);
    for (int f = 0; f < 7; ++f) atmosphere.advance();
    n = atmosphere.screen_px();
    screens.push_back(download(*ctx, atmosphere.screen(0), size_t(envs) * n * n));
    opds.push_back(opd_of(*ctx, atmosphere));
  }
  auto at = [n](const std::vector<float>& s, int e, int y, int x) { return s[(size_t(e) * n + y) * n + x]; };
  int64_t differ = 0;
  for (int e = 0; e < envs; ++e)
    for (int y = 0; y < n; ++y)
      for (int x = 0; x < n; ++x) {
        const float reference = at(screens[0], e, y, x);
        differ += at(screens[1], e, n - 1 - y, n - 1 - x) != reference;  // 270: rotated by 180 deg
        differ += at(screens[2], e, x, y) != reference;                  // 0: transposed
        differ += at(screens[3], e, n - 1 - x, n - 1 - y) != reference;  // 180: anti-transposed
      }
  EXPECT_EQ(differ, 0);
  // The pupil reads the mirrored window at the mirrored sub-pixel offset (equal up to rounding of 1 - f).
  std::vector<float> rotated(opds[0].size());
  for (int e = 0; e < envs; ++e)
    for (int y = 0; y < P; ++y)
      for (int x = 0; x < P; ++x) rotated[(size_t(e) * P + y) * P + x] = opds[1][(size_t(e) * P + P - 1 - y) * P + P - 1 - x];
  EXPECT_LT(testing::relative_l2(rotated, opds[0]), 1e-6);
}

// Layers moving exactly 1 or 2 px per frame towards 0, 90, 180 and 270 deg: each screen is the old one
// shifted, bit-for-bit, and the pupil reads the screens' windows exactly (zero sub-pixel offset).
TEST(AtmosphereScreens, IntegerShiftMovesScreensBitForBit) {
  auto ctx = testing::cpu_context();
  const double pixel = 0.125, frame_s = 0.125;  // v [m/s] = shift [px/frame], all exact in binary
  AtmosphereConfig cfg;
  cfg.r0_m = 0.16;
  cfg.layers = {{0.25, 0, 1, 0}, {0.25, 0, 1, 90}, {0.25, 0, 2, 180}, {0.25, 0, 1, 270}};
  const int motion_x[] = {0, 1, 0, -1}, motion_y[] = {1, 0, -2, 0};  // content motion, px/frame
  const int envs = 2, P = 16;
  Atmosphere atmosphere(*ctx, cfg, envs, P, pixel, frame_s, 5);
  const int n = atmosphere.screen_px(), m = atmosphere.margin_px();
  for (int frame = 0; frame < 3; ++frame) {
    std::vector<std::vector<float>> before;
    for (int l = 0; l < 4; ++l) before.push_back(download(*ctx, atmosphere.screen(l), size_t(envs) * n * n));
    atmosphere.advance();
    for (int l = 0; l < 4; ++l) {
      EXPECT_EQ(atmosphere.offset_x_px(l), 0.0);
      EXPECT_EQ(atmosphere.offset_y_px(l), 0.0);
      const auto after = download(*ctx, atmosphere.screen(l), size_t(envs) * n * n);
      int64_t compared = 0, differ = 0;
      for (int e = 0; e < envs; ++e)
        for (int y = 0; y < n; ++y)
          for (int x = 0; x < n; ++x) {
            const int sx = x - motion_x[l], sy = y - motion_y[l];
            if (sx < 0 || sx >= n || sy < 0 || sy >= n) continue;
            ++compared;
            differ += after[(size_t(e) * n + y) * n + x] != before[l][(size_t(e) * n + sy) * n + sx];
          }
      EXPECT_EQ(differ, 0) << "layer " << l << " frame " << frame;
      EXPECT_EQ(compared, int64_t(envs) * n * (n - std::abs(motion_x[l]) - std::abs(motion_y[l])));
      EXPECT_NE(after, before[l]) << "layer " << l << " did not move";
    }
  }
  // add_opd = the sum of the windows at offset m, exactly.
  const auto opd = opd_of(*ctx, atmosphere);
  std::vector<std::vector<float>> screens;
  for (int l = 0; l < 4; ++l) screens.push_back(download(*ctx, atmosphere.screen(l), size_t(envs) * n * n));
  int64_t differ = 0;
  for (int e = 0; e < envs; ++e)
    for (int y = 0; y < P; ++y)
      for (int x = 0; x < P; ++x) {
        float sum = 0.0f;
        for (int l = 0; l < 4; ++l) sum += screens[l][(size_t(e) * n + y + m) * n + x + m];
        differ += opd[(size_t(e) * P + y) * P + x] != sum;
      }
  EXPECT_EQ(differ, 0);
}

// Half a pixel per frame towards +x: the first frame reads halfway between neighbours (bilinear), the
// second has extruded one column and reads at offset 0 what frame 0 read one pixel to the left.
TEST(AtmosphereScreens, SubPixelMotionIsBilinearAndContinuous) {
  auto ctx = testing::cpu_context();
  const double pixel = 0.125, frame_s = 0.125;
  const int P = 16;
  Atmosphere atmosphere(*ctx, one_layer(0.16, 30.0, 0.5, 90.0), 1, P, pixel, frame_s, 9);
  const int n = atmosphere.screen_px(), m = atmosphere.margin_px();
  const auto screen0 = download(*ctx, atmosphere.screen(0), size_t(n) * n);
  const auto opd0 = opd_of(*ctx, atmosphere);
  atmosphere.advance();
  EXPECT_EQ(atmosphere.offset_x_px(0), -0.5);
  EXPECT_EQ(atmosphere.offset_y_px(0), 0.0);
  const auto opd1 = opd_of(*ctx, atmosphere);
  atmosphere.advance();
  EXPECT_EQ(atmosphere.offset_x_px(0), 0.0);
  const auto opd2 = opd_of(*ctx, atmosphere);
  for (int y = 0; y < P; ++y)
    for (int x = 0; x < P; ++x) {
      const float left = screen0[(y + m) * n + x + m - 1], centre = screen0[(y + m) * n + x + m];
      EXPECT_EQ(opd0[y * P + x], centre);
      EXPECT_FLOAT_EQ(opd1[y * P + x], 0.5f * left + 0.5f * centre);
      EXPECT_EQ(opd2[y * P + x], left);
    }
}

// set_wind (experiment 7): a layer moving 1 px/frame towards +y, turned by +90 deg, moves its content
// along +x from the next frame on (each screen the previous one shifted, bit for bit); doubled in
// speed it moves 2 px a frame. A half-pixel layer slowed to a quarter keeps its sub-pixel position
// (no jump): the offsets go on from where they were.
TEST(AtmosphereScreens, SetWindTurnsAndSpeedsUpTheFlowWithoutAJump) {
  auto ctx = testing::cpu_context();
  const double pixel = 0.125, frame_s = 0.125;  // v [m/s] = shift [px/frame]
  AtmosphereConfig cfg;
  cfg.r0_m = 0.16;
  cfg.layers = {{0.5, 0, 1, 0}, {0.5, 0, 0.5, 90}};
  const int envs = 2, P = 16;
  Atmosphere atmosphere(*ctx, cfg, envs, P, pixel, frame_s, 21);
  const int n = atmosphere.screen_px();
  auto moved_by = [&](const std::vector<float>& before, const std::vector<float>& after, int dx, int dy) {
    int64_t differ = 0;
    for (int e = 0; e < envs; ++e)
      for (int y = std::max(dy, 0); y < n + std::min(dy, 0); ++y)
        for (int x = std::max(dx, 0); x < n + std::min(dx, 0); ++x)
          differ += after[(size_t(e) * n + y) * n + x] != before[(size_t(e) * n + y - dy) * n + x - dx];
    return differ == 0 && after != before;
  };
  auto screen = [&](int l) { return download(*ctx, atmosphere.screen(l), size_t(envs) * n * n); };
  std::vector<float> s0 = screen(0);
  atmosphere.advance();
  EXPECT_TRUE(moved_by(s0, screen(0), 0, 1)) << "towards 0 deg: +y";
  EXPECT_EQ(atmosphere.offset_x_px(1), -0.5);

  atmosphere.set_wind({1, 0.25}, {90, 90});  // layer 0 turned by +90 deg, layer 1 slowed
  EXPECT_EQ(atmosphere.wind_direction_deg(0), 90.0);
  EXPECT_EQ(atmosphere.wind_speed_mps(1), 0.25);
  EXPECT_EQ(atmosphere.offset_x_px(1), -0.5) << "the sub-pixel position is kept";
  s0 = screen(0);
  const std::vector<float> s1 = screen(1);
  atmosphere.advance();
  EXPECT_TRUE(moved_by(s0, screen(0), 1, 0)) << "towards 90 deg: +x";
  EXPECT_EQ(atmosphere.offset_x_px(1), -0.75);
  EXPECT_EQ(screen(1), s1) << "no whole pixel yet at 0.25 px/frame from -0.5";
  atmosphere.advance();
  EXPECT_EQ(atmosphere.offset_x_px(1), 0.0);
  EXPECT_TRUE(moved_by(s1, screen(1), 1, 0));

  atmosphere.set_wind({2, 0.25}, {90, 90});
  s0 = screen(0);
  atmosphere.advance();
  EXPECT_TRUE(moved_by(s0, screen(0), 2, 0)) << "twice the speed: 2 px a frame";
  EXPECT_EQ(atmosphere.offset_x_px(0), 0.0);
  EXPECT_EQ(atmosphere.offset_y_px(0), 0.0);

  EXPECT_THROW(atmosphere.set_wind({1}, {0, 0}), Error);
  EXPECT_THROW(atmosphere.set_wind({-1, 1}, {0, 0}), Error);
}

// Three paper layers with fractional motion along both axes: env e of a 3-env run is the 1-env run
// with seed + e, bit-for-bit (counter-based noise, and on the CPU one product per env).
TEST(AtmosphereScreens, EnvironmentUsesSeedPlusIndex) {
  auto ctx = testing::cpu_context();
  AtmosphereConfig cfg;  // 0.5/0.35/0.15, 15/15/35 m/s towards 0/20/180 deg
  cfg.r0_m = 0.12;
  const int P = 24, envs = 3, frames = 6;
  const double pixel = 0.125, frame_s = 0.02;  // 2.4 and 5.6 px per frame
  const uint32_t seed = 77;
  Atmosphere batch(*ctx, cfg, envs, P, pixel, frame_s, seed);
  for (int f = 0; f < frames; ++f) batch.advance();
  const int n = batch.screen_px();
  const auto batch_opd = opd_of(*ctx, batch);
  for (int e = 0; e < envs; ++e) {
    Atmosphere single(*ctx, cfg, 1, P, pixel, frame_s, seed + e);
    for (int f = 0; f < frames; ++f) single.advance();
    for (int l = 0; l < batch.layers(); ++l) {
      const auto all = download(*ctx, batch.screen(l), size_t(envs) * n * n);
      const auto one = download(*ctx, single.screen(l), size_t(n) * n);
      EXPECT_TRUE(std::equal(one.begin(), one.end(), all.begin() + size_t(e) * n * n)) << "env " << e << " layer " << l;
    }
    const auto opd = opd_of(*ctx, single);
    EXPECT_TRUE(std::equal(opd.begin(), opd.end(), batch_opd.begin() + size_t(e) * P * P)) << "env " << e;
  }
  Atmosphere other(*ctx, cfg, 1, P, pixel, frame_s, seed + 100);
  EXPECT_NE(opd_of(*ctx, other), std::vector<float>(batch_opd.begin(), batch_opd.begin() + P * P));
}

TEST(AtmosphereScreens, SetR0RescalesScreensAndAmplitude) {
  auto ctx = testing::cpu_context();
  AtmosphereConfig cfg;
  cfg.r0_m = 0.16;
  Atmosphere a(*ctx, cfg, 2, 16, 0.125, 1e-3, 3), b(*ctx, cfg, 2, 16, 0.125, 1e-3, 3);
  b.set_r0(0.08);
  EXPECT_EQ(b.r0_m(), 0.08);
  EXPECT_NEAR(b.layer_r0_m(0), 0.08 * std::pow(0.5, -0.6), 1e-12);
  const float factor = static_cast<float>(std::pow(0.5, -5.0 / 6.0));
  const auto opd_a = opd_of(*ctx, a), opd_b = opd_of(*ctx, b);
  for (size_t i = 0; i < opd_a.size(); ++i) EXPECT_NEAR(opd_b[i], factor * opd_a[i], 1e-5f * (1 + std::fabs(opd_b[i])));
  // Later extrusions draw the same normals with the new amplitude: the screens stay proportional.
  for (int f = 0; f < 30; ++f) {
    a.advance();
    b.advance();
  }
  const auto later_a = opd_of(*ctx, a), later_b = opd_of(*ctx, b);
  std::vector<float> scaled(later_a.size());
  for (size_t i = 0; i < later_a.size(); ++i) scaled[i] = factor * later_a[i];
  EXPECT_LT(testing::relative_l2(later_b, scaled), 1e-5);
  EXPECT_THROW(b.set_r0(0.0), Error);
}

TEST(AtmosphereScreens, RejectsBadArguments) {
  auto ctx = testing::cpu_context();
  AtmosphereConfig cfg;
  EXPECT_THROW(Atmosphere(*ctx, cfg, 0, 16, 0.125, 1e-3, 1), Error);
  EXPECT_THROW(Atmosphere(*ctx, cfg, 1, 16, -1.0, 1e-3, 1), Error);
  cfg.layers.clear();
  EXPECT_THROW(Atmosphere(*ctx, cfg, 1, 16, 0.125, 1e-3, 1), Error);
}

// ---- CPU vs GPU parity ----

// Same seed on both drivers, 3 paper layers, 2 envs, 20 frames with extrusions along x and y. The
// screens drift apart by fp32 rounding (cuBLAS vs Eigen summation order, CUDA vs libm in Box-Muller,
// FMA contraction), re-injected by every extrusion.
TEST(AtmosphereParity, AddOpdAfterFrames) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  AtmosphereConfig cfg;
  cfg.r0_m = 0.12;
  const int P = 64, envs = 2, frames = 20;
  const double pixel = 0.125, frame_s = 0.01;  // 1.2 and 2.8 px per frame
  auto run = [&](const Context& ctx) {
    Atmosphere atmosphere(ctx, cfg, envs, P, pixel, frame_s, 1234);
    for (int f = 0; f < frames; ++f) atmosphere.advance();
    std::vector<float> screens;
    const int n = atmosphere.screen_px();
    for (int l = 0; l < atmosphere.layers(); ++l) {
      auto s = download(ctx, atmosphere.screen(l), size_t(envs) * n * n);
      screens.insert(screens.end(), s.begin(), s.end());
    }
    return std::make_pair(opd_of(ctx, atmosphere), screens);
  };
  const auto on_cpu = run(*cpu), on_gpu = run(*gpu);
  const double opd_error = testing::relative_l2(on_gpu.first, on_cpu.first);
  const double screen_error = testing::relative_l2(on_gpu.second, on_cpu.second);
  std::printf("  relative L2 CPU vs GPU: add_opd %.2e, screens %.2e\n", opd_error, screen_error);
  EXPECT_LT(opd_error, testing::kParityFp32);
  EXPECT_LT(screen_error, testing::kParityFp32);
}

}  // namespace
}  // namespace strehl
