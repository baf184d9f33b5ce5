// The SAC action path (SPEC.md section 5; paper_code.md section 5, filter_actions and
// step_process_rl_action): the policy's map a (G x G, in [-1, 1], masked) read at the valid
// actuators, filtered as the authors store it, a_f = F_hh a + tt2pzt(pzt2tt a) (the HDDM part
// modal-filtered, the TT part carried by its HDDM-grid equivalent), and the command increment
// da = freedom x [F_hh a_f ; pzt2tt a_f] volts (freedom 10 V: 0.1 um on the HDDM, 0.005 arcsec on TT),
// which the integrator adds: C_t = C_{t-1} + z + da. Both maps are one GEMM for all agents.
#pragma once
#include "engine/calibration/calibration.h"
#include "engine/calibration/grid_map.h"
#include "engine/core/buffer.h"

namespace strehl {

class SacActionMap {
 public:
  // command_filter: the integrator's F ((n + 2) x (n + 2)), for filtered_increment(); without it that is refused.
  SacActionMap(const Context& ctx, const Calibration& calibration, double freedom_v, int agents,
               const Eigen::MatrixXd* command_filter = nullptr);

  // policy_action: agents x G x G (device). Writes the command increment (agents x (n + 2) volts, HDDM
  // then TT) and, unless stored_action is null (acting without a replay), the filtered map a_f
  // (agents x G x G) that the replay stores: gather(), increment(), store().
  void apply(const float* policy_action, float* stored_action, float* increment_v);
  // apply()'s parts. values: agents x n, the map read at the valid actuators.
  void gather(const float* policy_action, float* values) const;
  void increment(const float* values, float* increment_v) const;  // da
  void store(const float* values, float* stored_action);          // a_f on the grid
  // F da (agents x (n + 2)) straight from the policy's maps (agents x G x G) by one product with F x the increment's
  // map x the gather, (n + 2) x G G, row-major, zero at the cells of no actuator (filtered_increment_matrix): the
  // critical path's one product after the policy (SacTraining::control, Integrator::integrate_prefiltered*).
  void filtered_increment(const float* policy_action, float* filtered_v) const;
  const float* filtered_increment_matrix() const { return filtered_increment_.data(); }
  int grid_cells() const { return grid_.out_px() * grid_.out_px(); }  // G x G

  int agents() const { return agents_; }
  int actuators() const { return actuators_; }

 private:
  const Context& ctx_;
  int agents_, actuators_;
  GridMap grid_;
  // n x n (a -> a_f), (n + 2) x n (a -> da) and (n + 2) x G G (the map -> F da), row-major (gemm_row_major)
  Buffer<float> filter_, increment_, filtered_increment_;
  Buffer<float> values_, filtered_;   // agents x n
};

}  // namespace strehl
