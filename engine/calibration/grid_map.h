// Device scatter / gather between per-actuator vectors and the virtual-DM grid (SPEC.md section 3),
// centred in an out_px x out_px frame (the 40x40 map zero-padded 12 px to the 64x64 U-Net frame).
#pragma once
#include "engine/calibration/virtual_dm.h"
#include "engine/core/buffer.h"

namespace strehl {

class GridMap {
 public:
  GridMap(const Context& ctx, const VirtualDm& vdm, int out_px);

  // out (envs x out_px x out_px) = values (envs x n) on their cells, 0 elsewhere.
  void scatter(const float* values, int envs, float* out) const;
  // values (envs x n) = grid (envs x out_px x out_px) at the actuators' cells.
  void gather(const float* grid, int envs, float* values) const;

  int actuators() const { return actuators_; }
  int out_px() const { return out_px_; }
  int pad_px() const { return pad_px_; }

 private:
  const Context& ctx_;
  int actuators_, out_px_, pad_px_;
  Buffer<int> cells_;  // per actuator: index in the out_px x out_px frame
};

}  // namespace strehl
