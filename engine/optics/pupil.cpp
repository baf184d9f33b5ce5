#include "engine/optics/pupil.h"

#include <cmath>

namespace strehl {

Pupil::Pupil(const Context& ctx, const TelescopeConfig& telescope, int pixels)
    : pixels_(pixels), diameter_m_(telescope.diameter_m), obstruction_(telescope.obstruction) {
  host_mask_.assign(static_cast<std::size_t>(pixels) * pixels, 0.f);
  const double c = centre(), outer = 0.5 * pixels, inner = 0.5 * pixels * obstruction_;
  for (int y = 0; y < pixels; ++y)
    for (int x = 0; x < pixels; ++x) {
      double r = std::hypot(x - c, y - c);
      if (r < outer && r >= inner) {
        host_mask_[static_cast<std::size_t>(y) * pixels + x] = 1.f;
        ++valid_count_;
      }
    }
  mask_ = Buffer<float>::from_host(ctx, {pixels, pixels}, host_mask_);
}

}  // namespace strehl
