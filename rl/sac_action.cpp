#include "rl/sac_action.h"

#include "engine/core/gemm.h"
#include "rl/unet_reconstructor.h"

namespace strehl {

SacActionMap::SacActionMap(const Context& ctx, const Calibration& calibration, double freedom_v, int agents)
    : ctx_(ctx),
      agents_(agents),
      actuators_(int(calibration.valid_actuators.size())),
      grid_(ctx, calibration.vdm, calibration.vdm.size) {
  const int n = actuators_;
  const Eigen::MatrixXd split = -negative_split_matrix(calibration);  // [F_hh ; pzt2tt], (n + 2) x n
  const Eigen::MatrixXd& tt2pzt = calibration.tt_projectors.tt2pzt;   // n x 2
  const Eigen::MatrixXd filter = split.topRows(n) + tt2pzt * split.bottomRows(2);
  filter_ = Buffer<float>::from_host(ctx, {n, n}, row_major_floats(filter));
  increment_ = Buffer<float>::from_host(ctx, {n + 2, n}, row_major_floats(freedom_v * split * filter));
  values_ = Buffer<float>(ctx, {agents, n});
  filtered_ = Buffer<float>(ctx, {agents, n});
}

void SacActionMap::apply(const float* policy_action, float* stored_action, float* increment_v) {
  const int n = actuators_;
  grid_.gather(policy_action, agents_, values_.data());
  gemm_row_major(ctx_, n + 2, agents_, n, 1.0f, increment_.data(), values_.data(), n, 0.0f, increment_v, n + 2);
  if (!stored_action) return;
  gemm_row_major(ctx_, n, agents_, n, 1.0f, filter_.data(), values_.data(), n, 0.0f, filtered_.data(), n);
  grid_.scatter(filtered_.data(), agents_, stored_action);
}

}  // namespace strehl
