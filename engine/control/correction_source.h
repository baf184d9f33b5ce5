// A reconstructor that is not the command matrix (the U-Net, in rl/): it turns the WFS camera into
// a correction in volts that the integrator adds with its own gain. The engine knows only this
// interface; the learning code implements it.
#pragma once

namespace strehl {

class CorrectionSource {
 public:
  virtual ~CorrectionSource() = default;
  // camera: envs x C x C photons after noise, on the device. Returns envs x (n + 2) volts on the
  // device (HDDM then TT), valid until the next call.
  virtual const float* correction(const float* camera) = 0;
};

}  // namespace strehl
