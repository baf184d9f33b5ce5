// The science camera at the target wavelength: PSF = |FFT(pupil exp(i 2pi/lambda OPD))|^2 / N_pupil^2,
// so a flat wavefront peaks at exactly 1. Short-exposure Strehl = peak of this frame's PSF (anywhere);
// long-exposure Strehl = peak of the PSF summed since the last reset, over the frame count (it
// includes image motion; it is not the mean of short-exposure values).
#pragma once
#include <memory>
#include <vector>

#include "engine/config/system_config.h"
#include "engine/core/buffer.h"
#include "engine/core/fft.h"
#include "engine/optics/pupil.h"

namespace strehl {

class ScienceCamera {
 public:
  ScienceCamera(const Context& ctx, const ScienceConfig& config, const Pupil& pupil, int envs);
  ~ScienceCamera();

  // One short exposure of residual OPD (envs x P x P, um); accumulates the long exposure.
  // Device work only: it may be captured in a CUDA graph.
  void expose(const float* opd_um);
  void reset_long_exposure();

  int fft_size() const { return fft_size_; }
  double pixel_arcsec() const;
  int64_t long_exposure_frames() const;  // frames summed since the last reset (kept on the device)
  const float* short_exposure_psf() const { return psf_.data(); }  // envs x N x N, native FFT order
  const float* short_exposure_strehl() const { return strehl_se_.data(); }  // envs, on the device
  std::vector<float> short_exposure_strehl_host() const;
  std::vector<float> long_exposure_strehl_host() const;
  // Mean of the short-exposure Strehl over the frames since the last reset (kept on the device).
  std::vector<float> mean_short_exposure_strehl_host() const;
  // PSF of env e with the zero frequency moved to the centre (N/2, N/2), host copy.
  std::vector<float> centred_psf(int env, bool long_exposure) const;

 private:
  const Context& ctx_;
  ScienceConfig config_;
  const Pupil& pupil_;
  int envs_, fft_size_;
  std::unique_ptr<Fft2d> fft_;
  Buffer<cfloat> field_;
  Buffer<float> psf_, psf_sum_, strehl_se_, strehl_se_sum_;
  Buffer<int> frames_;  // device-side so that expose() is pure device work (CUDA-graph replayable)
  mutable Buffer<float> peak_scratch_;
};

}  // namespace strehl
