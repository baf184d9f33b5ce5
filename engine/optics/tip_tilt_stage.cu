#include "engine/optics/tip_tilt_stage.h"

#include "kernels/launch.h"

namespace strehl {

namespace {
constexpr double kRadPerArcsec = 4.84813681109536e-6;
}

TipTiltStage::TipTiltStage(const Context& ctx, double arcsec_per_volt, const Pupil& pupil)
    : ctx_(ctx), pupil_(pupil), um_per_volt_per_pixel_(arcsec_per_volt * kRadPerArcsec * pupil.pixel_size_m() * 1e6) {}

double TipTiltStage::opd_per_volt(int axis, int x, int y) const {
  if (pupil_.host_mask()[static_cast<std::size_t>(y) * pupil_.pixels() + x] == 0.f) return 0.0;
  return um_per_volt_per_pixel_ * ((axis == 0 ? x : y) - pupil_.centre());
}

void TipTiltStage::add_opd(const float* commands_v, int envs, float* opd_um) const {
  const int P = pupil_.pixels();
  const int64_t plane = int64_t(P) * P;
  const float* mask = pupil_.mask();
  const float k = float(um_per_volt_per_pixel_), c = float(pupil_.centre());
  for_each(ctx_, plane * envs, [=] STREHL_HD(int64_t i) {
    int64_t e = i / plane, p = i - e * plane;
    int y = int(p / P), x = int(p - int64_t(y) * P);
    opd_um[i] += mask[p] * k * (commands_v[2 * e] * (x - c) + commands_v[2 * e + 1] * (y - c));
  });
}

}  // namespace strehl
