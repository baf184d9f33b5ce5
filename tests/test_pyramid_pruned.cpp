// The pruned pyramid propagation against the full fft_size^2 one (same pupil-image pixels, same
// measurement, same photon normalisation), the strided 1-D FFT wrapper it is built on against a
// direct DFT, and GPU vs CPU parity of the pruned path.
#include <chrono>
#include <cmath>
#include <complex>
#include <iostream>
#include <numeric>
#include <random>

#include "engine/config/config_io.h"
#include "engine/core/fft1d.h"
#include "engine/optics/pupil.h"
#include "engine/optics/pyramid_wfs.h"
#include "tests/test_inputs.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

using testing::small_config;

using testing::test_phase;

using testing::download;

struct WfsFrame {
  std::vector<float> image;         // envs x C x C
  std::vector<float> pupil_images;  // envs x 4 x S x S, cropped from the image
  std::vector<float> measurement;   // envs x measurement_count
  std::vector<double> image_sum;    // per env
  std::vector<double> outside_sum;  // per env: |image| outside the four pupil images
  double seconds = 0;               // one noise-free sense()
};

WfsFrame sense_once(const Context& ctx, SystemConfig c, const std::string& propagation, const std::vector<float>& opd,
                    int envs) {
  c.wfs.propagation = propagation;
  const int P = c.pupil.pixels, S = c.wfs.subapertures;
  Pupil pupil(ctx, c.telescope, P);
  PyramidWfs wfs(ctx, c.wfs, c.telescope, pupil, envs, c.loop.frame_s, 5);
  EXPECT_EQ(wfs.pruned(), propagation == "pruned");
  auto d_opd = Buffer<float>::from_host(ctx, {envs, P, P}, opd);
  auto start = std::chrono::steady_clock::now();
  wfs.sense(d_opd.data(), 0, false);
  ctx.synchronize();
  WfsFrame f;
  f.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const int C = wfs.camera_px();
  f.image = download(ctx, wfs.image(), size_t(envs) * C * C);
  f.measurement = download(ctx, wfs.measurement(), size_t(envs) * wfs.measurement_count());
  for (int e = 0; e < envs; ++e) {
    const float* img = f.image.data() + size_t(e) * C * C;
    std::vector<char> inside(size_t(C) * C, 0);
    for (int q = 0; q < 4; ++q) {
      auto [x0, y0] = wfs.pupil_image_origin(q);
      for (int y = 0; y < S; ++y)
        for (int x = 0; x < S; ++x) {
          f.pupil_images.push_back(img[(y0 + y) * C + x0 + x]);
          inside[(y0 + y) * C + x0 + x] = 1;
        }
    }
    double total = 0, outside = 0;
    for (int i = 0; i < C * C; ++i) {
      total += img[i];
      if (!inside[i]) outside += std::fabs(img[i]);
    }
    f.image_sum.push_back(total);
    f.outside_sum.push_back(outside);
  }
  return f;
}

// Pruned and full on the CPU: the same pupil-image pixels and measurement; the full camera holds the
// photon budget, the pruned one is 0 outside the pupil images.
void expect_pruned_matches_full(const SystemConfig& c, int envs, double tolerance = 1e-5) {
  auto ctx = testing::cpu_context();
  const auto opd = test_phase(envs, c.pupil.pixels, 21, 0.1);
  WfsFrame full = sense_once(*ctx, c, "full", opd, envs);
  WfsFrame pruned = sense_once(*ctx, c, "pruned", opd, envs);
  EXPECT_LT(testing::relative_l2(pruned.pupil_images, full.pupil_images), tolerance);
  EXPECT_LT(testing::relative_l2(pruned.measurement, full.measurement), tolerance);
  const double photons = photons_per_frame(c.wfs, c.telescope, c.loop.frame_s);
  for (int e = 0; e < envs; ++e) {
    EXPECT_NEAR(full.image_sum[e] / photons, 1.0, 1e-5);
    EXPECT_EQ(pruned.outside_sum[e], 0.0);
    // Light outside the pupil images is real (the pruned path normalises by the Parseval total).
    EXPECT_LT(pruned.image_sum[e] / photons, 0.999);
    EXPECT_GT(pruned.image_sum[e] / photons, 0.2);
  }
  // A non-trivial test: the signals are O(1), not a flat-wavefront zero.
  double rms = std::sqrt(std::inner_product(full.measurement.begin(), full.measurement.end(), full.measurement.begin(), 0.0) /
                         full.measurement.size());
  EXPECT_GT(rms, 0.05);
  std::cout << "[ pruned ] " << c.name << " " << (c.wfs.field_stop_arcsec > 0 ? c.wfs.field_stop_shape : "no") << " stop, " << c.wfs.apex << " apex, "
            << (c.wfs.modulation_lambda_over_d > 0 ? c.wfs.modulation_points : 1) << " point(s): image rel L2 "
            << testing::relative_l2(pruned.pupil_images, full.pupil_images) << ", measurement rel L2 "
            << testing::relative_l2(pruned.measurement, full.measurement) << "; CPU sense " << full.seconds << " s full, "
            << pruned.seconds << " s pruned\n";
}

TEST(PyramidPruned, MatchesFullRoundStopPixelApex) { expect_pruned_matches_full(small_config(), 2); }

TEST(PyramidPruned, MatchesFullSquareStopCornerApex) {
  SystemConfig c = small_config();
  c.wfs.field_stop_shape = "square";
  c.wfs.apex = "corner";
  expect_pruned_matches_full(c, 2);
}

TEST(PyramidPruned, MatchesFullModulatedRoundStopCornerApex) {
  SystemConfig c = small_config();
  c.wfs.modulation_lambda_over_d = 3;
  c.wfs.modulation_points = 8;
  c.wfs.apex = "corner";
  expect_pruned_matches_full(c, 2);
}

TEST(PyramidPruned, MatchesFullModulatedSquareStopPixelApex) {
  SystemConfig c = small_config();
  c.wfs.modulation_lambda_over_d = 3;
  c.wfs.modulation_points = 8;
  c.wfs.field_stop_shape = "square";
  expect_pruned_matches_full(c, 1);
}

TEST(PyramidPruned, MatchesFullWithoutFieldStop) {
  // No stop: every focal bin is kept (K = N), only the pupil rows and the pupil-image bands are pruned.
  SystemConfig c = small_config();
  c.wfs.field_stop_arcsec = 0;
  expect_pruned_matches_full(c, 1);
}

TEST(PyramidPruned, MatchesFullPaperSystem) { expect_pruned_matches_full(SystemConfig{}, 1); }

TEST(PyramidPruned, FlatWavefrontReferenceMatchesFull) {
  auto ctx = testing::cpu_context();
  SystemConfig c = small_config();
  std::vector<float> ref[2];
  int i = 0;
  for (const char* propagation : {"full", "pruned"}) {
    c.wfs.propagation = propagation;
    Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
    PyramidWfs wfs(*ctx, c.wfs, c.telescope, pupil, 1, c.loop.frame_s, 1);
    ref[i++] = download(*ctx, wfs.reference(), wfs.measurement_count());
  }
  EXPECT_LT(testing::relative_l2(ref[1], ref[0]), 1e-5);
}

TEST(PyramidPruned, FieldStopBeyondHalfTheFftIsAnErrorNamingTheKeys) {
  auto ctx = testing::cpu_context();
  SystemConfig c = small_config();
  c.wfs.field_stop_arcsec = 8.0;  // radius ~183 focal px > 256 / 2
  Pupil pupil(*ctx, c.telescope, c.pupil.pixels);
  try {
    PyramidWfs wfs(*ctx, c.wfs, c.telescope, pupil, 1, c.loop.frame_s, 1);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("wfs.field_stop_arcsec"), std::string::npos) << what;
    EXPECT_NE(what.find("wfs.fft_size"), std::string::npos) << what;
    EXPECT_NE(what.find("wfs.propagation"), std::string::npos) << what;
  }
  c.wfs.propagation = "full";  // the full path has no such limit
  EXPECT_NO_THROW(PyramidWfs(*ctx, c.wfs, c.telescope, pupil, 1, c.loop.frame_s, 1));
}

// Batched strided 1-D FFTs against a direct DFT: columns of a rows x cols array (stride cols,
// distance 1) out of place, and the input must come back unchanged.
std::vector<cfloat> strided_fft(const Context& ctx, const std::vector<cfloat>& host, int length, int batch, bool inverse) {
  auto in = Buffer<cfloat>::from_host(ctx, {length, batch}, host);
  Buffer<cfloat> out(ctx, {length, batch});
  Fft1d fft(ctx, length, batch, {batch, 1}, {batch, 1}, FftPlacement::out_of_place);
  EXPECT_EQ(fft.input_extent(), int64_t(length) * batch);
  if (inverse)
    fft.inverse(in.data(), out.data());
  else
    fft.forward(in.data(), out.data());
  auto back = in.download();
  for (size_t i = 0; i < host.size(); ++i) EXPECT_TRUE(back[i].re == host[i].re && back[i].im == host[i].im) << "input changed at " << i;
  return out.download();
}

std::vector<float> as_floats(const std::vector<cfloat>& v) {
  std::vector<float> out;
  for (auto c : v) {
    out.push_back(c.re);
    out.push_back(c.im);
  }
  return out;
}

TEST(PyramidPruned, StridedFft1dMatchesDirectDft) {
  auto ctx = testing::cpu_context();
  const int length = 96, batch = 7;
  std::mt19937 rng(4);
  std::normal_distribution<float> normal(0, 1);
  std::vector<cfloat> host(size_t(length) * batch);
  for (auto& v : host) v = {normal(rng), normal(rng)};
  for (bool inverse : {false, true}) {
    std::vector<cfloat> expect(host.size());
    const double sign = inverse ? 1 : -1;
    for (int b = 0; b < batch; ++b)
      for (int k = 0; k < length; ++k) {
        std::complex<double> acc = 0;
        for (int n = 0; n < length; ++n)
          acc += std::complex<double>(host[size_t(n) * batch + b].re, host[size_t(n) * batch + b].im) *
                 std::polar(1.0, sign * 2 * M_PI * double(k) * n / length);
        expect[size_t(k) * batch + b] = {float(acc.real()), float(acc.imag())};
      }
    auto got = strided_fft(*ctx, host, length, batch, inverse);
    EXPECT_LT(testing::relative_l2(as_floats(got), as_floats(expect)), testing::kParityFft);
  }
}

TEST(PyramidPruned, StridedFft1dGpuMatchesCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  const int length = 2048, batch = 3 * 521;
  std::mt19937 rng(6);
  std::normal_distribution<float> normal(0, 1);
  std::vector<cfloat> host(size_t(length) * batch);
  for (auto& v : host) v = {normal(rng), normal(rng)};
  for (bool inverse : {false, true})
    EXPECT_LT(testing::relative_l2(as_floats(strided_fft(*gpu, host, length, batch, inverse)),
                                   as_floats(strided_fft(*cpu, host, length, batch, inverse))),
              testing::kParityFft);
}

// GPU vs CPU on the pruned path, twice in a row on the GPU (the zero padding of the work buffers
// must survive a frame: a transform that wrote into its input would change the second frame).
void expect_pruned_gpu_parity(const SystemConfig& c, int envs) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  const int P = c.pupil.pixels;
  const auto phase = test_phase(envs, P, 9, 0.1);
  std::vector<float> image[2], meas[2];
  int i = 0;
  for (const Context* ctx : {cpu.get(), gpu.get()}) {
    Pupil pupil(*ctx, c.telescope, P);
    PyramidWfs wfs(*ctx, c.wfs, c.telescope, pupil, envs, c.loop.frame_s, 77);
    ASSERT_TRUE(wfs.pruned());
    auto opd = Buffer<float>::from_host(*ctx, {envs, P, P}, phase);
    wfs.sense(opd.data(), 0, false);
    auto first = download(*ctx, wfs.image(), size_t(envs) * wfs.camera_px() * wfs.camera_px());
    wfs.sense(opd.data(), 1, false);
    image[i] = download(*ctx, wfs.image(), first.size());
    meas[i] = download(*ctx, wfs.measurement(), size_t(envs) * wfs.measurement_count());
    EXPECT_LT(testing::relative_l2(image[i], first), 1e-7) << "second frame differs on " << device_name(ctx->device());
    ++i;
  }
  EXPECT_LT(testing::relative_l2(image[1], image[0]), testing::kParityPipeline);
  EXPECT_LT(testing::relative_l2(meas[1], meas[0]), testing::kParityPipeline);
}

TEST(PyramidPruned, GpuMatchesCpuSmallModulated) {
  SystemConfig c = small_config();
  c.wfs.modulation_lambda_over_d = 3;
  c.wfs.modulation_points = 8;
  c.wfs.apex = "corner";
  expect_pruned_gpu_parity(c, 3);
}

TEST(PyramidPruned, GpuMatchesCpuPaperSystem) { expect_pruned_gpu_parity(SystemConfig{}, 2); }

}  // namespace
}  // namespace strehl
