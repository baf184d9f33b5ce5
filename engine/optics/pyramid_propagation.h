// Pruned propagation through the pyramid WFS: the same pupil -> focal mask -> pupil images as the
// full fft_size^2 FFTs of PyramidWfs, but computed with separable 1-D transforms over only the rows
// and columns that are non-zero (the pupil, the field-stop block) or needed (the four pupil images).
#pragma once
#include <array>
#include <memory>
#include <vector>

#include "engine/core/buffer.h"
#include "engine/core/fft1d.h"

namespace strehl {

struct PrunedPyramidSetup {
  int fft_size = 0;        // N: the full propagation's FFT size
  int pupil_px = 0;        // P: pupil samples across, placed at offset (N - P) / 2 on both axes
  int binning = 1;         // high-resolution px per camera px; P / binning camera px per pupil image
  int stop_radius_px = -1; // the focal mask is zero outside |u|, |v| <= radius (signed bins); < 0: no stop
  // Where the low / high pupil-image bands start, in high-resolution px (the same on x and y): pupil
  // image q covers x from band_origin_px[q & 1], y from band_origin_px[q >> 1], P px each.
  std::array<int, 2> band_origin_px = {0, 0};
  const float* pupil_mask = nullptr;  // P x P amplitude on the context's device (not owned)
  float wavenumber_per_um = 0.f;      // 2 pi / lambda: phase = k * OPD
  float pupil_centre_px = 0.f;        // pivot of the tilts
  std::vector<std::array<float, 2>> tilts = {{0.f, 0.f}};  // (x, y) rad per pupil px, one per modulation point
};

// Napkin, paper system (N = 2048, P = 448, stop R = 260 so K = 2R + 1 = 521 kept bins, bin = 8), per
// env and modulation point, counting N-point 1-D FFTs (one 2-D N^2 FFT = 2N of them):
//   full:    2-D forward + 2-D inverse                   = 4N         = 8192 FFTs, ~0.92 GFLOP
//   pruned:  P row FFTs (forward, the pupil rows)
//          + K column FFTs (forward, the stop columns)
//          + K column FFTs (inverse, the stop columns)
//          + 2P row FFTs (inverse, the two bands of pupil-image rows)
//                                                        = 3P + 2K    = 2386 FFTs, ~0.27 GFLOP (3.4x fewer)
// Bytes moved (fp32 complex, 8 B): full ~ 32 MiB field write + 2 x 2-D FFT (>= 2 x 64 MiB) + mask
// pass 96 MiB + binning 32 MiB read ~ 0.4 GiB; pruned ~ 1.5 MiB field + FFTs over P x N (7 MiB),
// K x N (2 x 8.1 MiB) and 2P x N (14 MiB) arrays, each read and written once (~75 MiB), + gathers,
// mask and binning (~20 MiB) ~ 0.1 GiB. Memory: ~60 MiB per env of work buffers (full: 32 MiB field
// + cuFFT's 2-D work area). Outputs: the four S x S pupil images (S = P / bin) and the total flux,
// by Parseval sum|g|^2 = N^2 sum|F M|^2 over the K x K block (g = unnormalised inverse of F M).
class PrunedPyramidPropagation {
 public:
  // `focal_mask` is the full N x N complex mask in native FFT order ([ky][kx]); only its K x K block
  // of kept bins is used, and the constructor checks that it is zero everywhere else.
  PrunedPyramidPropagation(const Context& ctx, int envs, const PrunedPyramidSetup& setup,
                           const std::vector<cfloat>& focal_mask);
  ~PrunedPyramidPropagation();
  PrunedPyramidPropagation(const PrunedPyramidPropagation&) = delete;
  PrunedPyramidPropagation& operator=(const PrunedPyramidPropagation&) = delete;

  // One exposure on OPD (envs x P x P, um): all modulation points, intensities summed. Afterwards
  // pupil_images() and flux() hold |E|^2 in the full propagation's units (unnormalised FFTs).
  void propagate(const float* opd_um);

  const float* pupil_images() const { return pupil_images_.data(); }  // envs x 4 x S x S
  const float* flux() const { return flux_.data(); }                  // envs: all N^2 px, all points

  int envs() const { return envs_; }
  int subapertures() const { return setup_.pupil_px / setup_.binning; }
  int kept_bins() const { return kept_; }  // K: focal bins kept per axis

  // The steps of propagate(), public only because CUDA lambdas may not live in private members.
  void write_pupil_field(const float* opd_um, float tilt_x, float tilt_y);
  void gather_stop_columns();
  void apply_focal_mask(bool first);  // first modulation point: overwrite the accumulators
  void gather_band_rows();
  void bin_pupil_images(bool first);

 private:
  const Context& ctx_;
  int envs_;
  PrunedPyramidSetup setup_;
  int kept_ = 0, kept_positive_ = 0;  // K bins: native 0 .. kept_positive_-1, then the top K - kept_positive_
  std::unique_ptr<Fft1d> rows_forward_, columns_, rows_inverse_;
  // Zero-padded transform inputs (only their non-zero part is rewritten; out-of-place FFTs keep the
  // zeros) and the transform outputs, two of them aliased (see the constructor).
  Buffer<cfloat> pupil_rows_, stop_columns_, masked_columns_, band_rows_;
  Buffer<cfloat> wide_rows_, column_spectra_;
  Buffer<cfloat> mask_block_;
  Buffer<float> focal_power_, pupil_images_, flux_;
};

}  // namespace strehl
