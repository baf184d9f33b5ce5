#include "rl/sac_action.h"

#include "engine/core/gemm.h"
#include "rl/unet_reconstructor.h"

namespace strehl {

SacActionMap::SacActionMap(const Context& ctx, const Calibration& calibration, double freedom_v, int agents,
                           const Eigen::MatrixXd* command_filter)
    : ctx_(ctx),
      agents_(agents),
      actuators_(int(calibration.valid_actuators.size())),
      grid_(ctx, calibration.vdm, calibration.vdm.size) {
  const int n = actuators_;
  const Eigen::MatrixXd split = -negative_split_matrix(calibration);  // [F_hh ; pzt2tt], (n + 2) x n
  const Eigen::MatrixXd& tt2pzt = calibration.tt_projectors.tt2pzt;   // n x 2
  const Eigen::MatrixXd filter = split.topRows(n) + tt2pzt * split.bottomRows(2);
  const Eigen::MatrixXd increment = freedom_v * split * filter;
  filter_ = Buffer<float>::from_host(ctx, {n, n}, row_major_floats(filter));
  increment_ = Buffer<float>::from_host(ctx, {n + 2, n}, row_major_floats(increment));
  if (command_filter) {
    STREHL_REQUIRE(command_filter->rows() == n + 2 && command_filter->cols() == n + 2, "SAC action map: a command filter of ",
                   command_filter->rows(), " x ", command_filter->cols(), " for ", n + 2, " commands");
    const Eigen::MatrixXd by_actuator = *command_filter * increment;  // (n + 2) x n
    const int cells = calibration.vdm.size * calibration.vdm.size;
    Eigen::MatrixXd by_cell = Eigen::MatrixXd::Zero(n + 2, cells);
    for (int j = 0; j < n; ++j) by_cell.col(calibration.vdm.cell[j]) = by_actuator.col(j);
    filtered_increment_ = Buffer<float>::from_host(ctx, {n + 2, cells}, row_major_floats(by_cell));
  }
  values_ = Buffer<float>(ctx, {agents, n});
  filtered_ = Buffer<float>(ctx, {agents, n});
}

void SacActionMap::apply(const float* policy_action, float* stored_action, float* increment_v) {
  gather(policy_action, values_.data());
  increment(values_.data(), increment_v);
  if (stored_action) store(values_.data(), stored_action);
}

void SacActionMap::gather(const float* policy_action, float* values) const { grid_.gather(policy_action, agents_, values); }

void SacActionMap::increment(const float* values, float* increment_v) const {
  const int n = actuators_;
  gemm_row_major(ctx_, n + 2, agents_, n, 1.0f, increment_.data(), values, n, 0.0f, increment_v, n + 2);
}

void SacActionMap::store(const float* values, float* stored_action) {
  const int n = actuators_;
  gemm_row_major(ctx_, n, agents_, n, 1.0f, filter_.data(), values, n, 0.0f, filtered_.data(), n);
  grid_.scatter(filtered_.data(), agents_, stored_action);
}

void SacActionMap::filtered_increment(const float* policy_action, float* filtered_v) const {
  STREHL_REQUIRE(filtered_increment_.data(), "internal: SacActionMap::filtered_increment() without the command filter");
  const int n = actuators_, cells = grid_cells();
  gemm_row_major(ctx_, n + 2, agents_, cells, 1.0f, filtered_increment_.data(), policy_action, cells, 0.0f, filtered_v,
                 n + 2);
}

}  // namespace strehl
