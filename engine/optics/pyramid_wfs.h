// The pyramid wavefront sensor, batched over environments: pupil field exp(i 2pi/lambda OPD) in an
// fft_size^2 array -> FFT -> field stop x 4-face pyramid phase mask -> inverse FFT -> |.|^2 ->
// binning to the camera -> flux normalisation to the photon budget -> Poisson + read noise ->
// masked-pixel measurement (valid-pixel intensity over the mean valid intensity, minus a reference).
// Optional modulation: K tilted copies of the pupil field, one pass each, intensities summed.
// wfs.propagation = "pruned" (default) computes the same pupil images with separable 1-D transforms
// (PrunedPyramidPropagation) and the total flux by Parseval; "full" keeps the fft_size^2 FFTs.
#pragma once
#include <array>
#include <memory>
#include <vector>

#include "engine/config/system_config.h"
#include "engine/core/buffer.h"
#include "engine/core/fft.h"
#include "engine/optics/pupil.h"
#include "engine/optics/pyramid_propagation.h"

namespace strehl {

// Photons per frame collected over the unobstructed aperture for a guide star of this magnitude.
double photons_per_frame(const WfsConfig& wfs, const TelescopeConfig& telescope, double frame_s);

class PyramidWfs {
 public:
  // The flux of noise-free exposures whose normalised signal must not depend on the magnitude (the
  // reference, the calibration).
  static constexpr double kFluxFreePhotons = 1e6;

  PyramidWfs(const Context& ctx, const WfsConfig& config, const TelescopeConfig& telescope, const Pupil& pupil,
             int envs, double frame_s, uint32_t seed);
  // The same with one noise seed per environment (seeds.size() == envs).
  PyramidWfs(const Context& ctx, const WfsConfig& config, const TelescopeConfig& telescope, const Pupil& pupil,
             int envs, double frame_s, const std::vector<uint32_t>& seeds);
  ~PyramidWfs();

  // Photons per frame of each environment (guide stars of different magnitudes in one batch);
  // the default is photons_per_frame of the config for all.
  void set_photons(const std::vector<double>& photons_per_env);

  // One exposure on residual OPD (envs x P x P, um). `frame` keys the noise streams (env e uses
  // seed + e), so a rerun with the same frames draws the same noise. noise=false for calibration.
  void sense(const float* opd_um, uint64_t frame, bool noise = true);
  // The same with the frame number read on the device, so a captured CUDA graph draws new noise
  // on every replay (the caller advances the counter).
  void sense_at_device_frame(const float* opd_um, const uint64_t* frame_on_device, bool noise = true);
  // Both of the above (frame_on_device wins when set). Public only because CUDA device lambdas may
  // not live in private member functions.
  void sense_frame(const float* opd_um, uint64_t frame, const uint64_t* frame_on_device, bool noise);

  // envs x C x C photons, before noise. The whole camera (light outside the pupil images included)
  // holds the photon budget; with wfs.propagation = "pruned" only the four pupil-image regions are
  // computed (equal to the full path's values there) and every pixel outside them is 0.
  const float* image() const { return image_.data(); }
  const float* noisy_image() const { return noisy_image_.data(); }  // after noise (= image if noise off)
  const float* measurement() const { return measurement_.data(); }  // envs x measurement_count()
  const float* reference() const { return reference_.data(); }      // measurement_count()

  int envs() const { return envs_; }
  int camera_px() const { return camera_px_; }
  int subapertures() const { return config_.subapertures; }  // pixels across one pupil image
  int binning() const { return binning_; }
  int fft_size() const { return config_.fft_size; }
  int valid_per_pupil() const { return valid_per_pupil_; }
  int measurement_count() const { return 4 * valid_per_pupil_; }
  double photons() const { return photons_; }  // of the config's magnitude
  double photons(int env) const { return env_photons_.at(env); }
  double focal_px_per_lambda_over_d() const { return double(config_.fft_size) / pupil_.pixels(); }
  double focal_px_arcsec() const;
  int field_stop_radius_px() const { return field_stop_radius_px_; }
  bool pruned() const { return pruned_ != nullptr; }
  // Camera pixel index (row-major in C x C) of each measurement, pupils A, B, C, D in turn.
  const std::vector<int>& valid_camera_pixels() const { return valid_camera_pixels_; }
  // Top-left camera pixel (x, y) of pupil image q (0..3: offsets (-,-), (+,-), (-,+), (+,+)).
  std::pair<int, int> pupil_image_origin(int q) const;

 private:
  void build_masks();
  void take_reference();
  const Context& ctx_;
  WfsConfig config_;
  const Pupil& pupil_;
  int envs_, binning_, camera_px_, valid_per_pupil_ = 0, field_stop_radius_px_ = 0;
  double photons_;
  std::vector<double> env_photons_;
  std::vector<std::array<float, 2>> tilts_;  // (x, y) rad per pupil px per modulation point, apex offset included
  std::unique_ptr<Fft2d> fft_;                // full propagation only
  std::unique_ptr<PrunedPyramidPropagation> pruned_;  // pruned propagation only
  Buffer<cfloat> field_, focal_mask_;
  Buffer<float> image_, noisy_image_, measurement_, reference_, flux_;
  Buffer<int> valid_index_;
  Buffer<uint32_t> seeds_;
  Buffer<float> photons_per_env_;
  std::vector<int> valid_camera_pixels_;
};

}  // namespace strehl
