#include "engine/calibration/influence.h"

#include <cmath>

namespace strehl {

PupilInfluence sample_influence(const Pupil& pupil, const DeformableMirror& hddm, const TipTiltStage& tip_tilt) {
  const int P = pupil.pixels(), n = hddm.actuator_count();
  PupilInfluence f;
  for (int p = 0; p < P * P; ++p)
    if (pupil.host_mask()[p] > 0) f.pixels.push_back(p);
  const int N = int(f.pixels.size());
  f.tip_tilt.resize(N, 2);
  f.tip_tilt_piston.resize(N, 3);
  for (int r = 0; r < N; ++r) {
    const int x = f.pixels[r] % P, y = f.pixels[r] / P;
    f.tip_tilt(r, 0) = tip_tilt.opd_per_volt(0, x, y);
    f.tip_tilt(r, 1) = tip_tilt.opd_per_volt(1, x, y);
    f.tip_tilt_piston(r, 0) = x - pupil.centre();
    f.tip_tilt_piston(r, 1) = y - pupil.centre();
    f.tip_tilt_piston(r, 2) = 1.0;
  }
  // A Gaussian IF is negligible beyond 4 sigma: visit only the pixels in that box.
  const double reach = 4 * hddm.sigma_px();
  std::vector<Eigen::Triplet<double>> entries;
  for (int a = 0; a < n; ++a) {
    const Actuator& act = hddm.actuators()[a];
    for (int r = 0; r < N; ++r) {
      const int x = f.pixels[r] % P, y = f.pixels[r] / P;
      if (std::fabs(x - act.x_px) > reach || std::fabs(y - act.y_px) > reach) continue;
      const double w = hddm.influence(a, x, y);
      if (w != 0.0) entries.emplace_back(r, a, w);
    }
  }
  f.hddm.resize(N, n);
  f.hddm.setFromTriplets(entries.begin(), entries.end());
  return f;
}

}  // namespace strehl
