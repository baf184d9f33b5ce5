// The science camera at the target wavelength: PSF = |FT(pupil exp(i 2pi/lambda OPD))|^2 / N_pupil^2,
// sampled as an fft_size-point FFT would, so a flat wavefront peaks at exactly 1. Short-exposure
// Strehl = peak of this frame's PSF; long-exposure Strehl = peak of the PSF summed since the last
// reset over the frame count (it includes image motion; it is not the mean of short-exposure values).
// science.window_px = 0 computes the whole PSF by FFT (peak anywhere, COMPASS); W > 0 computes only
// the W x W pixels about the optical axis by a matrix Fourier transform (two complex GEMMs, the same
// values at those pixels): far cheaper, and exact for the Strehl whenever the peak lies inside.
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

  int fft_size() const { return fft_size_; }    // the sampling: fft_size pixels span lambda/dx
  int psf_size() const { return psf_size_; }    // side of the PSF arrays: fft_size or the window
  bool windowed() const { return window_ > 0; }
  double pixel_arcsec() const;
  int64_t long_exposure_frames() const;  // frames summed since the last reset (kept on the device)
  const float* short_exposure_strehl() const { return strehl_se_.data(); }  // envs, on the device
  std::vector<float> short_exposure_strehl_host() const;
  std::vector<float> long_exposure_strehl_host() const;
  // Mean of the short-exposure Strehl over the frames since the last reset (kept on the device).
  std::vector<float> mean_short_exposure_strehl_host() const;
  // PSF of env e, psf_size x psf_size with the optical axis at (psf_size/2, psf_size/2), host copy.
  std::vector<float> centred_psf(int env, bool long_exposure) const;

  // Public only because CUDA device lambdas may not live in private member functions.
  void expose_fft(const float* opd_um);
  void expose_window(const float* opd_um);
  void accumulate(float norm);

 private:
  const Context& ctx_;
  ScienceConfig config_;
  const Pupil& pupil_;
  int envs_, fft_size_, window_, psf_size_;
  std::unique_ptr<Fft2d> fft_;
  Buffer<cfloat> field_;           // FFT: envs x N x N; window: envs x P x P
  Buffer<cfloat> dft_, half_, focal_;  // window only: W x P DFT rows, envs x (W x P), envs x (W x W)
  Buffer<float> psf_, psf_sum_, strehl_se_, strehl_se_sum_;
  Buffer<int> frames_;  // device-side so that expose() is pure device work (CUDA-graph replayable)
  mutable Buffer<float> peak_scratch_;
};

}  // namespace strehl
