// The virtual-DM geometry that the SAC state, reward and policy share, uploaded once: the px x px
// grid with one cell per valid actuator (SPEC.md section 3), its 0/1 mask, each actuator's
// 4-neighbours on the grid and tt2pzt (HDDM volts per TT volt). Cells are row * px + column with
// row = grid y and column = grid x, as VirtualDm::cell; the grid is 40 x 40 on the paper system.
#pragma once
#include <Eigen/Dense>
#include <cstdint>

#include "engine/calibration/calibration.h"
#include "engine/core/buffer.h"

namespace strehl {

// The columns of the neighbour table, in this order. The reward's argmax keeps the first of equal
// maxima in this order (sac_reward.h).
enum GridNeighbour : int { neighbour_up = 0, neighbour_down = 1, neighbour_left = 2, neighbour_right = 3 };
constexpr int kGridNeighbours = 4;
// up: row - 1, down: row + 1, left: column - 1, right: column + 1.

class SacGrid {
 public:
  // vdm: the virtual DM of the n actuators; tt2pzt: n x 2 (Calibration::tt_projectors.tt2pzt).
  SacGrid(const Context& ctx, const VirtualDm& vdm, const Eigen::MatrixXd& tt2pzt);
  SacGrid(const Context& ctx, const Calibration& calibration);

  const Context& context() const { return *ctx_; }
  const VirtualDm& vdm() const { return vdm_; }
  int px() const { return vdm_.size; }
  int64_t plane() const { return int64_t(vdm_.size) * vdm_.size; }
  int actuators() const { return int(vdm_.cell.size()); }

  // Device arrays.
  const int* cell() const { return cell_.data(); }                // n: cell of each actuator
  const int* actuator_at() const { return actuator_at_.data(); }  // plane: actuator on each cell, -1 where none
  const int* neighbours() const { return neighbours_.data(); }    // n x 4: neighbour actuator, -1 where none
  const float* tt2pzt() const { return tt2pzt_.data(); }          // 2 x n: row k = HDDM volts per volt of TT axis k
  const float* mask() const { return mask_.data(); }              // plane: 1 on actuator cells, 0 elsewhere

 private:
  const Context* ctx_;
  VirtualDm vdm_;
  Buffer<int> cell_, actuator_at_, neighbours_;
  Buffer<float> tt2pzt_, mask_;
};

}  // namespace strehl
