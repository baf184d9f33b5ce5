#include "engine/optics/pyramid_wfs.h"

#include <cmath>

#include "kernels/launch.h"
#include "kernels/random.h"
#include "kernels/reduce.h"

namespace strehl {

namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kArcsecPerRad = 206264.80624709636;

// Signed frequency index of FFT bin k (native order).
STREHL_HD inline int signed_frequency(int k, int n) { return k < n / 2 ? k : k - n; }
}  // namespace

double photons_per_frame(const WfsConfig& wfs, const TelescopeConfig& t, double frame_s) {
  double area = kPi / 4 * t.diameter_m * t.diameter_m * (1 - t.obstruction * t.obstruction);
  return wfs.zero_point * std::pow(10.0, -0.4 * wfs.magnitude) * frame_s * wfs.throughput * area;
}

PyramidWfs::PyramidWfs(const Context& ctx, const WfsConfig& config, const TelescopeConfig& telescope,
                       const Pupil& pupil, int envs, double frame_s, uint32_t seed)
    : PyramidWfs(ctx, config, telescope, pupil, envs, frame_s, consecutive_seeds(seed, envs)) {}

PyramidWfs::PyramidWfs(const Context& ctx, const WfsConfig& config, const TelescopeConfig& telescope,
                       const Pupil& pupil, int envs, double frame_s, const std::vector<uint32_t>& seeds)
    : ctx_(ctx), config_(config), pupil_(pupil), envs_(envs) {
  STREHL_REQUIRE(envs >= 1 && int(seeds.size()) == envs, "wfs: ", seeds.size(), " seeds for ", envs, " environments");
  seeds_ = Buffer<uint32_t>::from_host(ctx, {envs}, seeds);
  const int P = pupil.pixels(), N = config.fft_size, S = config.subapertures;
  STREHL_REQUIRE(P % S == 0, "wfs.subapertures = ", S, " must divide pupil.pixels = ", P,
                 " (each detector pixel bins an integer number of pupil samples)");
  binning_ = P / S;
  STREHL_REQUIRE(N % binning_ == 0 && N > P, "wfs.fft_size = ", N, " must exceed pupil.pixels = ", P,
                 " and be a multiple of the binning ", binning_);
  STREHL_REQUIRE((N - P) % (2 * binning_) == 0, "wfs.fft_size - pupil.pixels = ", N - P,
                 " must be a multiple of 2 x binning (", 2 * binning_, ") so that pupil images fall on whole camera pixels");
  camera_px_ = N / binning_;
  const int origin = (N - P) / 2 / binning_, sep = config.pupil_separation_px;
  STREHL_REQUIRE(origin - sep >= 0 && origin + sep + S <= camera_px_, "wfs.pupil_separation_px = ", sep,
                 " puts the pupil images outside the ", camera_px_, " px camera");
  STREHL_REQUIRE(2 * sep >= S, "wfs.pupil_separation_px = ", sep, " makes the pupil images (", S, " px) overlap");
  photons_ = photons_per_frame(config, telescope, frame_s);
  STREHL_REQUIRE(config.propagation == "full" || config.propagation == "pruned", "wfs.propagation = '",
                 config.propagation, "' must be one of: full, pruned");

  // Modulation points as pupil tilts (rad per pupil px), plus half a focal pixel for a corner apex.
  const int points = config.modulation_lambda_over_d > 0 ? config.modulation_points : 1;
  const double modulation = 2 * kPi * config.modulation_lambda_over_d / P;
  const float corner_tilt = config.apex == "corner" ? float(-kPi / N) : 0.f;
  for (int point = 0; point < points; ++point)
    tilts_.push_back({float(modulation * std::sin(2 * kPi * point / points)) + corner_tilt,
                      float(modulation * std::cos(2 * kPi * point / points)) + corner_tilt});

  // Zeroed once: the pruned path writes only the pupil-image regions.
  image_ = Buffer<float>::zeros(ctx, {envs, camera_px_, camera_px_});
  noisy_image_ = Buffer<float>(ctx, {envs, camera_px_, camera_px_});
  flux_ = Buffer<float>(ctx, {envs});
  build_masks();
  // The reference at a fixed flux: in exact arithmetic the normalised signal does not depend on it,
  // and this way its float bits do not depend on the magnitude either (batches of magnitudes).
  set_photons(std::vector<double>(envs, kFluxFreePhotons));
  take_reference();
  set_photons(std::vector<double>(envs, photons_));
}

PyramidWfs::~PyramidWfs() = default;

void PyramidWfs::set_photons(const std::vector<double>& photons_per_env) {
  STREHL_REQUIRE(int(photons_per_env.size()) == envs_, "wfs: ", photons_per_env.size(), " photon counts for ", envs_,
                 " environments");
  for (double p : photons_per_env) STREHL_REQUIRE(p >= 0 && std::isfinite(p), "wfs: photons per frame ", p, " must be >= 0");
  env_photons_ = photons_per_env;
  std::vector<float> host(photons_per_env.begin(), photons_per_env.end());
  if (!photons_per_env_.data())
    photons_per_env_ = Buffer<float>::from_host(ctx_, {envs_}, host);
  else
    photons_per_env_.upload(host);  // in place: a captured frame graph keeps its pointer
}

double PyramidWfs::focal_px_arcsec() const {
  double lambda_over_d_arcsec = config_.wavelength_um * 1e-6 / pupil_.diameter_m() * kArcsecPerRad;
  return lambda_over_d_arcsec / focal_px_per_lambda_over_d();
}

std::pair<int, int> PyramidWfs::pupil_image_origin(int q) const {
  const int origin = (config_.fft_size - pupil_.pixels()) / 2 / binning_, sep = config_.pupil_separation_px;
  return {origin + (q & 1 ? sep : -sep), origin + (q & 2 ? sep : -sep)};
}

void PyramidWfs::build_masks() {
  const int N = config_.fft_size;
  // Field stop and pyramid in one complex mask, native FFT order. Apex on the focal pixel of the PSF
  // centre ("pixel", COMPASS) or on the corner between four pixels ("corner": the pupil field carries a
  // half-pixel tilt so the PSF centre sits there too).
  field_stop_radius_px_ = config_.field_stop_arcsec > 0 ? int(config_.field_stop_arcsec / focal_px_arcsec() / 2) : 0;
  const double offset = config_.apex == "corner" ? 0.5 : 0.0;
  const double slope = 2 * kPi * config_.pupil_separation_px * binning_ / N;  // rad per focal pixel
  const double radius = field_stop_radius_px_;
  const bool round = config_.field_stop_shape == "round", has_stop = config_.field_stop_arcsec > 0;
  std::vector<cfloat> mask(static_cast<std::size_t>(N) * N);
  for (int ky = 0; ky < N; ++ky)
    for (int kx = 0; kx < N; ++kx) {
      double u = signed_frequency(kx, N) + offset, v = signed_frequency(ky, N) + offset;
      bool pass = !has_stop || (round ? u * u + v * v < radius * radius : std::fabs(u) <= radius && std::fabs(v) <= radius);
      double theta = -slope * (std::fabs(u) + std::fabs(v));
      mask[static_cast<std::size_t>(ky) * N + kx] = pass ? cfloat{float(std::cos(theta)), float(std::sin(theta))} : cfloat{0, 0};
    }
  if (config_.propagation == "full") {
    focal_mask_ = Buffer<cfloat>::from_host(ctx_, {N, N}, mask);
    fft_ = std::make_unique<Fft2d>(ctx_, envs_, N, N);
    field_ = Buffer<cfloat>(ctx_, {envs_, N, N});
  } else {
    // Pruned: the stop's bounding square of 2R + 1 bins per axis must fit in the N bins.
    STREHL_REQUIRE(!has_stop || field_stop_radius_px_ < N / 2, "wfs.field_stop_arcsec = ", config_.field_stop_arcsec,
                   " gives a field-stop radius of ", field_stop_radius_px_, " focal px; wfs.propagation = pruned needs it below wfs.fft_size / 2 = ",
                   N / 2, " (use a smaller stop or wfs.propagation = full)");
    const int origin = (N - pupil_.pixels()) / 2, sep = config_.pupil_separation_px * binning_;
    PrunedPyramidSetup setup;
    setup.fft_size = N;
    setup.pupil_px = pupil_.pixels();
    setup.binning = binning_;
    setup.stop_radius_px = has_stop ? field_stop_radius_px_ : -1;
    setup.band_origin_px = {origin - sep, origin + sep};
    setup.pupil_mask = pupil_.mask();
    setup.wavenumber_per_um = float(2 * kPi / config_.wavelength_um);
    setup.pupil_centre_px = float(pupil_.centre());
    setup.tilts = tilts_;
    pruned_ = std::make_unique<PrunedPyramidPropagation>(ctx_, envs_, setup, mask);
  }

  // Valid pixels: detector pixels whose geometric pupil coverage reaches valid_fraction, the same set
  // in each of the four pupil images.
  const int S = config_.subapertures, P = pupil_.pixels();
  const auto& pm = pupil_.host_mask();
  std::vector<std::pair<int, int>> valid;
  for (int j = 0; j < S; ++j)
    for (int i = 0; i < S; ++i) {
      double covered = 0;
      for (int dy = 0; dy < binning_; ++dy)
        for (int dx = 0; dx < binning_; ++dx) covered += pm[static_cast<std::size_t>(j * binning_ + dy) * P + i * binning_ + dx];
      covered /= binning_ * binning_;
      if (covered > 0 && covered >= config_.valid_fraction) valid.push_back({i, j});
    }
  valid_per_pupil_ = int(valid.size());
  STREHL_REQUIRE(valid_per_pupil_ > 0, "wfs.valid_fraction = ", config_.valid_fraction, " leaves no valid pixel");
  valid_camera_pixels_.clear();
  for (int q = 0; q < 4; ++q) {
    auto [ox, oy] = pupil_image_origin(q);
    for (auto [i, j] : valid) valid_camera_pixels_.push_back((oy + j) * camera_px_ + ox + i);
  }
  valid_index_ = Buffer<int>::from_host(ctx_, {int64_t(valid_camera_pixels_.size())}, valid_camera_pixels_);
  measurement_ = Buffer<float>(ctx_, {envs_, measurement_count()});
  reference_ = Buffer<float>::zeros(ctx_, {measurement_count()});
}

void PyramidWfs::take_reference() {
  // Flat wavefront, no noise: the reference is its normalised valid-pixel intensity (or 1 if "uniform").
  const int n = measurement_count();
  if (config_.reference == "uniform") {
    reference_.upload(std::vector<float>(n, 1.f));
    return;
  }
  Buffer<float> flat = Buffer<float>::zeros(ctx_, {envs_, pupil_.pixels(), pupil_.pixels()});
  sense(flat.data(), 0, false);
  // measurement = normalised intensity - 0 (reference is still zero): env 0 is the reference.
  ctx_.copy_on_device(reference_.data(), measurement_.data(), sizeof(float) * n);
  ctx_.synchronize();
}

void PyramidWfs::sense(const float* opd_um, uint64_t frame, bool noise) { sense_frame(opd_um, frame, nullptr, noise); }

void PyramidWfs::sense_at_device_frame(const float* opd_um, const uint64_t* frame_on_device, bool noise) {
  sense_frame(opd_um, 0, frame_on_device, noise);
}

void PyramidWfs::sense_frame(const float* opd_um, uint64_t frame, const uint64_t* frame_on_device, bool noise) {
  const int N = config_.fft_size, P = pupil_.pixels(), C = camera_px_, bin = binning_;
  const int64_t plane = int64_t(N) * N, pupil_plane = int64_t(P) * P, camera_plane = int64_t(C) * C;
  const int origin = (N - P) / 2;
  const float* photons = photons_per_env_.data();
  float* image = image_.data();
  float* flux = flux_.data();

  if (pruned_) {
    // The four pupil images and the Parseval flux, then normalised into their camera regions (the
    // rest of the camera stays 0). Napkin: 4 S^2 values per env, nothing next to the transforms.
    pruned_->propagate(opd_um);
    const int S = config_.subapertures, sep = config_.pupil_separation_px, camera_origin = origin / bin;
    const int64_t images_per_env = 4 * int64_t(S) * S;
    const float* pupil_images = pruned_->pupil_images();
    const float* total_flux = pruned_->flux();
    for_each(ctx_, images_per_env * envs_, [=] STREHL_HD(int64_t i) {
      const int64_t e = i / images_per_env, rest = i - e * images_per_env;
      const int q = int(rest / (int64_t(S) * S)), c = int(rest % (int64_t(S) * S));
      const int x = camera_origin + (q & 1 ? sep : -sep) + c % S, y = camera_origin + (q & 2 ? sep : -sep) + c / S;
      const float total = total_flux[e];
      image[e * camera_plane + int64_t(y) * C + x] = total > 0 ? pupil_images[i] * (photons[e] / total) : 0.f;
    });
  } else {
    const float k = float(2 * kPi / config_.wavelength_um);
    const float centre = float(pupil_.centre());
    const float* pupil_mask = pupil_.mask();
    cfloat* field = field_.data();
    const cfloat* focal_mask = focal_mask_.data();
    image_.fill_zero();
    for (const auto& tilt : tilts_) {
      const float tilt_x = tilt[0], tilt_y = tilt[1];
      // Pupil field, zero outside the pupil. Napkin: writes envs x N^2 x 8 B (32 MiB per env at 2048).
      for_each(ctx_, plane * envs_, [=] STREHL_HD(int64_t i) {
        int64_t e = i / plane, p = i - e * plane;
        int y = int(p / N) - origin, x = int(p % N) - origin;
        cfloat value{0.f, 0.f};
        if (x >= 0 && x < P && y >= 0 && y < P) {
          int64_t q = int64_t(y) * P + x;
          float a = pupil_mask[q];
          if (a != 0.f) {
            float phase = k * opd_um[e * pupil_plane + q] + tilt_x * (x - centre) + tilt_y * (y - centre);
            value = {a * cosf(phase), a * sinf(phase)};
          }
        }
        field[i] = value;
      });
      fft_->forward(field);
      for_each(ctx_, plane * envs_, [=] STREHL_HD(int64_t i) {
        cfloat f = field[i], m = focal_mask[i % plane];
        field[i] = {f.re * m.re - f.im * m.im, f.re * m.im + f.im * m.re};
      });
      fft_->inverse(field);
      // |E|^2 summed over bin x bin blocks onto the camera (one thread per camera pixel).
      for_each(ctx_, camera_plane * envs_, [=] STREHL_HD(int64_t i) {
        int64_t e = i / camera_plane, c = i - e * camera_plane;
        int cy = int(c / C), cx = int(c % C);
        const cfloat* base = field + e * plane + int64_t(cy) * bin * N + int64_t(cx) * bin;
        float acc = 0.f;
        for (int dy = 0; dy < bin; ++dy)
          for (int dx = 0; dx < bin; ++dx) {
            cfloat f = base[int64_t(dy) * N + dx];
            acc += f.re * f.re + f.im * f.im;
          }
        image[i] += acc;
      });
    }

    // Flux: the whole camera holds exactly the photon budget (what the field stop removed is lost
    // before the detector, so renormalise after it, as COMPASS does).
    segmented_sum(ctx_, image, envs_, camera_plane, flux);
    for_each(ctx_, camera_plane * envs_, [=] STREHL_HD(int64_t i) {
      const int64_t e = i / camera_plane;
      const float total = flux[e];
      image[i] = total > 0 ? image[i] * (photons[e] / total) : 0.f;
    });
  }

  float* noisy = noisy_image_.data();
  const bool poisson = noise && config_.photon_noise;
  const float read_noise = noise ? float(config_.read_noise_e) : 0.f;
  const uint32_t* seeds = seeds_.data();
  for_each(ctx_, camera_plane * envs_, [=] STREHL_HD(int64_t i) {
    int64_t e = i / camera_plane, c = i - e * camera_plane;
    uint64_t index = (frame_on_device ? *frame_on_device : frame) * uint64_t(camera_plane) + uint64_t(c);
    RandomKey photon_key{seeds[e], uint32_t(RandomStream::photon_noise)};
    RandomKey read_key{seeds[e], uint32_t(RandomStream::read_noise)};
    float v = poisson ? float(poisson_sample(photon_key, index, image[i])) : image[i];
    if (read_noise > 0.f) v += read_noise * float(standard_normal(read_key, index));
    noisy[i] = v;
  });

  // Masked pixels: s_i = I_i / mean(I_valid) - ref_i; an empty frame gives -ref (COMPASS).
  const int n = measurement_count();
  const int* valid = valid_index_.data();
  float* meas = measurement_.data();
  const float* ref = reference_.data();
  for_each(ctx_, int64_t(n) * envs_, [=] STREHL_HD(int64_t i) {
    int64_t e = i / n, m = i - e * n;
    meas[i] = noisy[e * camera_plane + valid[m]];
  });
  segmented_sum(ctx_, meas, envs_, n, flux);
  for_each(ctx_, int64_t(n) * envs_, [=] STREHL_HD(int64_t i) {
    int64_t e = i / n, m = i - e * n;
    float total = flux[e];
    meas[i] = (total > 0 ? meas[i] * (float(n) / total) : 0.f) - ref[m];
  });
}

}  // namespace strehl
