#include "engine/optics/science_camera.h"

#include <cmath>

#include "kernels/launch.h"
#include "kernels/reduce.h"

namespace strehl {

namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kArcsecPerRad = 206264.80624709636;
}  // namespace

ScienceCamera::ScienceCamera(const Context& ctx, const ScienceConfig& config, const Pupil& pupil, int envs)
    : ctx_(ctx), config_(config), pupil_(pupil), envs_(envs) {
  fft_size_ = config.fft_size;
  if (fft_size_ == 0) {  // COMPASS: the smallest power of two above 2P (2.29 px per lambda/D at P = 448)
    fft_size_ = 1;
    while (fft_size_ <= 2 * pupil.pixels()) fft_size_ *= 2;
  }
  STREHL_REQUIRE(fft_size_ >= pupil.pixels(), "science.fft_size = ", fft_size_, " is smaller than the pupil (",
                 pupil.pixels(), " px)");
  const int N = fft_size_;
  fft_ = std::make_unique<Fft2d>(ctx, envs, N, N);
  field_ = Buffer<cfloat>(ctx, {envs, N, N});
  psf_ = Buffer<float>(ctx, {envs, N, N});
  psf_sum_ = Buffer<float>::zeros(ctx, {envs, N, N});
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

// Napkin (P = 448, N = 1024): field write 8 MiB, FFT ~3 passes of 8 MiB, |.|^2 + accumulate 12 MiB,
// max 4 MiB: ~50 MiB per environment-frame.
void ScienceCamera::expose(const float* opd_um) {
  const int N = fft_size_, P = pupil_.pixels();
  const int64_t plane = int64_t(N) * N, pupil_plane = int64_t(P) * P;
  const float k = float(2 * kPi / config_.wavelength_um);
  const float norm = float(1.0 / (double(pupil_.valid_count()) * double(pupil_.valid_count())));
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

std::vector<float> ScienceCamera::mean_short_exposure_strehl_host() const {
  auto sums = strehl_se_sum_.download();
  const int64_t frames = long_exposure_frames();
  for (auto& s : sums) s = frames > 0 ? float(s / double(frames)) : 0.f;
  return sums;
}

std::vector<float> ScienceCamera::short_exposure_strehl_host() const { return strehl_se_.download(); }

std::vector<float> ScienceCamera::long_exposure_strehl_host() const {
  const int64_t frames = long_exposure_frames();
  if (frames == 0) return std::vector<float>(envs_, 0.f);
  const int64_t plane = int64_t(fft_size_) * fft_size_;
  segmented_max(ctx_, psf_sum_.data(), envs_, plane, peak_scratch_.data());
  auto peaks = peak_scratch_.download();
  for (auto& p : peaks) p = float(p / double(frames));
  return peaks;
}

std::vector<float> ScienceCamera::centred_psf(int env, bool long_exposure) const {
  const int N = fft_size_;
  const int64_t plane = int64_t(N) * N;
  std::vector<float> native(plane);
  const float* src = (long_exposure ? psf_sum_.data() : psf_.data()) + env * plane;
  ctx_.copy_to_host(native.data(), src, sizeof(float) * plane);
  const int64_t frames = long_exposure ? long_exposure_frames() : 1;
  double scale = frames > 0 ? 1.0 / frames : 1.0;
  std::vector<float> centred(plane);
  for (int y = 0; y < N; ++y)
    for (int x = 0; x < N; ++x)
      centred[int64_t((y + N / 2) % N) * N + (x + N / 2) % N] = float(native[int64_t(y) * N + x] * scale);
  return centred;
}

}  // namespace strehl
