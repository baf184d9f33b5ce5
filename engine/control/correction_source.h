// A reconstructor that is not the command matrix (the U-Net, in rl/): it turns the WFS camera into
// a correction in volts that the integrator adds with its own gain. The engine knows only this
// interface; the learning code implements it.
#pragma once
#include <functional>

namespace strehl {

class CorrectionSource {
 public:
  virtual ~CorrectionSource() = default;
  // camera: envs x C x C photons after noise, on the device. Returns envs x (n + 2) volts on the
  // device (HDDM then TT), valid until the next call.
  virtual const float* correction(const float* camera) = 0;
  // The same, calling `midway` once on the way, where the rest of the source's work leaves the card room for other
  // work beside it (the U-Net: after its deep levels, whose weight streams take the card's bandwidth). midway enqueues
  // work that does not touch the source's. Sources without such a point call it first.
  virtual const float* correction(const float* camera, const std::function<void()>& midway) {
    midway();
    return correction(camera);
  }
};

}  // namespace strehl
