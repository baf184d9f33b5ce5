// The tip-tilt stage: two Zernike tilts over the pupil. One volt tilts the wavefront by
// arcsec_per_volt arcsec, i.e. an OPD slope of arcsec_per_volt * 4.848e-6 m per metre of pupil.
#pragma once
#include "engine/optics/pupil.h"

namespace strehl {

class TipTiltStage {
 public:
  TipTiltStage(const Context& ctx, double arcsec_per_volt, const Pupil& pupil);
  // opd_um[e] += tilt of commands_v[e] = (tip along x, tilt along y) volts, on pupil pixels.
  void add_opd(const float* commands_v, int envs, float* opd_um) const;
  // OPD at pupil pixel (x, y) for 1 V on axis 0 (x) or 1 (y), in um.
  double opd_per_volt(int axis, int x, int y) const;

 private:
  const Context& ctx_;
  const Pupil& pupil_;
  double um_per_volt_per_pixel_;
};

}  // namespace strehl
