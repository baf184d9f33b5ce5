#include "engine/optics/science_camera.h"

#include <cmath>

#include "engine/core/gemm.h"
#include "kernels/launch.h"
#include "kernels/reduce.h"

namespace strehl {

namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kArcsecPerRad = 206264.80624709636;
}  // namespace

ScienceCamera::ScienceCamera(const Context& ctx, const ScienceConfig& config, const Pupil& pupil, int envs)
    : ctx_(ctx), config_(config), pupil_(pupil), envs_(envs), window_(config.window_px) {
  fft_size_ = config.fft_size;
  if (fft_size_ == 0) {  // COMPASS: the smallest power of two above 2P (2.29 px per lambda/D at P = 448)
    fft_size_ = 1;
    while (fft_size_ <= 2 * pupil.pixels()) fft_size_ *= 2;
  }
  const int N = fft_size_, P = pupil.pixels();
  STREHL_REQUIRE(N >= P, "science.fft_size = ", N, " is smaller than the pupil (", P, " px)");
  STREHL_REQUIRE(window_ <= N, "science.window_px = ", window_, " exceeds the PSF size science.fft_size = ", N);
  psf_size_ = window_ > 0 ? window_ : N;
  if (window_ > 0) {
    // DFT rows for the window frequencies u = w - W/2: dft(w, x) = exp(-2 pi i u x / N), column-major W x P.
    std::vector<cfloat> dft(size_t(window_) * P);
    for (int x = 0; x < P; ++x)
      for (int w = 0; w < window_; ++w) {
        double angle = -2 * kPi * double(w - window_ / 2) * x / N;
        dft[size_t(x) * window_ + w] = {float(std::cos(angle)), float(std::sin(angle))};
      }
    dft_ = Buffer<cfloat>::from_host(ctx, {P, window_}, dft);
    field_ = Buffer<cfloat>(ctx, {envs, P, P});
    half_ = Buffer<cfloat>(ctx, {envs, P, window_});
    focal_ = Buffer<cfloat>(ctx, {envs, window_, window_});
  } else {
    fft_ = std::make_unique<Fft2d>(ctx, envs, N, N);
    field_ = Buffer<cfloat>(ctx, {envs, N, N});
  }
  psf_ = Buffer<float>(ctx, {envs, psf_size_, psf_size_});
  psf_sum_ = Buffer<float>::zeros(ctx, {envs, psf_size_, psf_size_});
  strehl_se_ = Buffer<float>(ctx, {envs});
  strehl_se_sum_ = Buffer<float>::zeros(ctx, {envs});
  frames_ = Buffer<int>::zeros(ctx, {1});
  peak_scratch_ = Buffer<float>(ctx, {envs});
}

ScienceCamera::~ScienceCamera() = default;

double ScienceCamera::pixel_arcsec() const {
  return config_.wavelength_um * 1e-6 / pupil_.diameter_m() * kArcsecPerRad * pupil_.pixels() / fft_size_;
}

void ScienceCamera::reset_long_exposure() {
  psf_sum_.fill_zero();
  strehl_se_sum_.fill_zero();
  frames_.fill_zero();
}

void ScienceCamera::expose(const float* opd_um) {
  const double pupil_pixels = double(pupil_.valid_count());
  if (window_ > 0)
    expose_window(opd_um);
  else
    expose_fft(opd_um);
  accumulate(float(1.0 / (pupil_pixels * pupil_pixels)));
}

// Napkin (P = 448, N = 1024): field write 8 MiB, FFT ~3 passes of 8 MiB, |.|^2 + accumulate 12 MiB,
// max 4 MiB: ~50 MiB per environment-frame. The field is left in field_ (native FFT order).
void ScienceCamera::expose_fft(const float* opd_um) {
  const int N = fft_size_, P = pupil_.pixels();
  const int64_t plane = int64_t(N) * N, pupil_plane = int64_t(P) * P;
  const float k = float(2 * kPi / config_.wavelength_um);
  const float* mask = pupil_.mask();
  cfloat* field = field_.data();
  for_each(ctx_, plane * envs_, [=] STREHL_HD(int64_t i) {
    int64_t e = i / plane, p = i - e * plane;
    int y = int(p / N), x = int(p % N);
    cfloat value{0.f, 0.f};
    if (x < P && y < P) {
      int64_t q = int64_t(y) * P + x;
      if (mask[q] != 0.f) {
        float phase = k * opd_um[e * pupil_plane + q];
        value = {mask[q] * cosf(phase), mask[q] * sinf(phase)};
      }
    }
    field[i] = value;
  });
  fft_->forward(field);
}

// Napkin (P = 448, W = 64): 2 complex GEMMs, 448 x 448 x 64 + 448 x 64 x 64 = 14.7 M complex MACs
// (59 MFLOP) and ~2 MiB of traffic per environment-frame. The field ends in focal_, centred.
void ScienceCamera::expose_window(const float* opd_um) {
  const int P = pupil_.pixels(), W = window_;
  const int64_t pupil_plane = int64_t(P) * P;
  const float k = float(2 * kPi / config_.wavelength_um);
  const float* mask = pupil_.mask();
  cfloat* field = field_.data();
  for_each(ctx_, pupil_plane * envs_, [=] STREHL_HD(int64_t i) {
    int64_t q = i % pupil_plane;
    float phase = k * opd_um[i];
    field[i] = mask[q] != 0.f ? cfloat{mask[q] * cosf(phase), mask[q] * sinf(phase)} : cfloat{0.f, 0.f};
  });
  // Row-major E[y][x] is column-major E^T (P x P). half = dft (W x P) * E^T: half(u, y) = sum_x dft(u, x) E[y][x].
  gemm_complex_batched(ctx_, Transpose::no, Transpose::no, W, P, P, dft_.data(), W, 0, field, P, pupil_plane,
                       half_.data(), W, int64_t(W) * P, envs_);
  // focal = half * dft^T: focal(u, v) = sum_y half(u, y) dft(v, y), i.e. row-major F[v][u].
  gemm_complex_batched(ctx_, Transpose::no, Transpose::yes, W, W, P, half_.data(), W, int64_t(W) * P, dft_.data(), W,
                       0, focal_.data(), W, int64_t(W) * W, envs_);
}

void ScienceCamera::accumulate(float norm) {
  const int64_t plane = int64_t(psf_size_) * psf_size_;
  const cfloat* field = window_ > 0 ? focal_.data() : field_.data();
  float* psf = psf_.data();
  float* psf_sum = psf_sum_.data();
  for_each(ctx_, plane * envs_, [=] STREHL_HD(int64_t i) {
    cfloat f = field[i];
    float v = (f.re * f.re + f.im * f.im) * norm;
    psf[i] = v;
    psf_sum[i] += v;
  });
  segmented_max(ctx_, psf, envs_, plane, strehl_se_.data());
  const float* se = strehl_se_.data();
  float* se_sum = strehl_se_sum_.data();
  int* frames = frames_.data();
  for_each(ctx_, envs_, [=] STREHL_HD(int64_t e) {
    se_sum[e] += se[e];
    if (e == 0) ++*frames;
  });
}

int64_t ScienceCamera::long_exposure_frames() const { return frames_.download()[0]; }

std::vector<float> ScienceCamera::short_exposure_strehl_host() const { return strehl_se_.download(); }

std::vector<float> ScienceCamera::mean_short_exposure_strehl_host() const {
  auto sums = strehl_se_sum_.download();
  const int64_t frames = long_exposure_frames();
  for (auto& s : sums) s = frames > 0 ? float(s / double(frames)) : 0.f;
  return sums;
}


std::vector<float> ScienceCamera::long_exposure_strehl_host() const {
  const int64_t frames = long_exposure_frames();
  if (frames == 0) return std::vector<float>(envs_, 0.f);
  const int64_t plane = int64_t(psf_size_) * psf_size_;
  segmented_max(ctx_, psf_sum_.data(), envs_, plane, peak_scratch_.data());
  auto peaks = peak_scratch_.download();
  for (auto& p : peaks) p = float(p / double(frames));
  return peaks;
}

std::vector<float> ScienceCamera::centred_psf(int env, bool long_exposure) const {
  const int N = psf_size_;
  const int64_t plane = int64_t(N) * N;
  std::vector<float> stored(plane);
  const float* src = (long_exposure ? psf_sum_.data() : psf_.data()) + env * plane;
  ctx_.copy_to_host(stored.data(), src, sizeof(float) * plane);
  const int64_t frames = long_exposure ? long_exposure_frames() : 1;
  const double scale = frames > 0 ? 1.0 / frames : 1.0;
  // The window is stored centred already; the FFT PSF is in native order (zero frequency at 0, 0).
  const int shift = window_ > 0 ? 0 : N / 2;
  std::vector<float> centred(plane);
  for (int y = 0; y < N; ++y)
    for (int x = 0; x < N; ++x)
      centred[int64_t((y + shift) % N) * N + (x + shift) % N] = float(stored[int64_t(y) * N + x] * scale);
  return centred;
}

}  // namespace strehl
