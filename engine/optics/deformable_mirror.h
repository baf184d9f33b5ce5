// The high-order deformable mirror (HDDM): actuators on a square grid in Fried geometry (the end
// actuators on the pupil edge), Gaussian influence functions with a given coupling at one pitch,
// kept by a geometric test now and by the interaction-matrix threshold at calibration (select()).
// The shape is applied as a sparse gather, one output pixel per thread, batched over environments.
#pragma once
#include <vector>

#include "engine/config/system_config.h"
#include "engine/core/buffer.h"
#include "engine/optics/pupil.h"

namespace strehl {

struct Actuator {
  double x_px, y_px;  // position on the pupil grid (pixel units, same frame as Pupil pixels)
  int grid_x, grid_y; // index on the actuators x actuators virtual-DM grid (may be outside 0..n-1)
};

class DeformableMirror {
 public:
  DeformableMirror(const Context& ctx, const DmConfig& config, const Pupil& pupil);

  int actuator_count() const { return static_cast<int>(actuators_.size()); }
  const std::vector<Actuator>& actuators() const { return actuators_; }
  double pitch_px() const { return pitch_px_; }
  double sigma_px() const { return sigma_px_; }
  // opd_um[e] (envs x P x P) += HDDM shape of commands_v[e] (envs x actuator_count), on pupil pixels.
  void add_opd(const float* commands_v, int envs, float* opd_um) const;
  // Keep only the listed actuators (indices into actuators()), in that order.
  void select(const std::vector<int>& keep);
  // Influence of actuator a at pupil pixel p, in um per volt (host-side evaluation, for calibration).
  double influence(int actuator, int pixel_x, int pixel_y) const;

 private:
  void build_operator();
  const Context& ctx_;
  const Pupil& pupil_;
  DmConfig config_;
  double pitch_px_, sigma_px_, support_px_;
  std::vector<Actuator> actuators_;
  // CSR by pupil pixel: pixel_index[r] is the P x P index of row r; entries in [row_start[r], row_start[r+1]).
  Buffer<int> pixel_index_, row_start_, entry_actuator_;
  Buffer<float> entry_weight_;
  int64_t rows_ = 0;
};

}  // namespace strehl
