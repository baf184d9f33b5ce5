// Inputs shared by the optics tests: the small system and non-trivial phases (tilt plus smooth
// random terms, giving O(1) WFS signals rather than a flat-wavefront zero), and a device download.
#pragma once
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "engine/calibration/calibration.h"
#include "engine/config/config_io.h"
#include "tests/test_support.h"

namespace strehl::testing {

inline SystemConfig small_config() { return load_config(std::string(STREHL_SOURCE_DIR) + "/configs/small.yaml"); }

inline std::vector<float> test_phase(int envs, int P, unsigned seed, double rms_um) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0, 1);
  std::vector<float> opd(size_t(envs) * P * P);
  for (int e = 0; e < envs; ++e) {
    double a[6];
    for (double& v : a) v = normal(rng);
    for (int y = 0; y < P; ++y)
      for (int x = 0; x < P; ++x) {
        double u = (x - 0.5 * P) / P, v = (y - 0.5 * P) / P;
        double value = a[0] * u + a[1] * v + a[2] * std::sin(7 * u + a[3]) * std::cos(5 * v) + a[4] * std::cos(13 * u * v + a[5]);
        opd[(size_t(e) * P + y) * P + x] = float(rms_um * value);
      }
  }
  return opd;
}

// The whole calibration of a system on ctx's device (its own pupil and mirrors, discarded after).
inline Calibration calibrate(const Context& ctx, const SystemConfig& c) {
  Pupil pupil(ctx, c.telescope, c.pupil.pixels);
  DeformableMirror hddm(ctx, c.dm, pupil);
  TipTiltStage tip_tilt(ctx, c.dm.tt_arcsec_per_volt, pupil);
  return calibrate_system(ctx, c, pupil, hddm, tip_tilt, ctx.on_gpu() ? 64 : 16);
}

template <class T>
std::vector<T> download(const Context& ctx, const T* p, size_t n) {
  std::vector<T> out(n);
  ctx.copy_to_host(out.data(), p, n * sizeof(T));
  return out;
}

}  // namespace strehl::testing
