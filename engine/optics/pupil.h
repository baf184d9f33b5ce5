// The telescope pupil sampled on P x P pixels: a binary disc of diameter D with a central obstruction,
// centred on the array centre ((P-1)/2, between pixels for even P). A pixel is in the pupil when its
// centre lies inside the annulus. This is the support on which every OPD map of the engine lives.
#pragma once
#include <vector>

#include "engine/config/system_config.h"
#include "engine/core/buffer.h"

namespace strehl {

class Pupil {
 public:
  Pupil(const Context& ctx, const TelescopeConfig& telescope, int pixels);

  int pixels() const { return pixels_; }
  double diameter_m() const { return diameter_m_; }
  double pixel_size_m() const { return diameter_m_ / pixels_; }
  double obstruction() const { return obstruction_; }
  int64_t valid_count() const { return valid_count_; }
  const std::vector<float>& host_mask() const { return host_mask_; }  // P x P, 1 inside
  const float* mask() const { return mask_.data(); }                  // on the context's device
  // Pixel coordinates relative to the pupil centre, in pixels.
  double centre() const { return 0.5 * (pixels_ - 1); }

 private:
  int pixels_;
  double diameter_m_, obstruction_;
  int64_t valid_count_ = 0;
  std::vector<float> host_mask_;
  Buffer<float> mask_;
};

}  // namespace strehl
