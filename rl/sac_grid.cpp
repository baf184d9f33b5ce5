#include "rl/sac_grid.h"

#include <vector>

#include "engine/core/error.h"

namespace strehl {

SacGrid::SacGrid(const Context& ctx, const VirtualDm& vdm, const Eigen::MatrixXd& tt2pzt) : ctx_(&ctx), vdm_(vdm) {
  const int n = actuators(), px = vdm.size;
  STREHL_REQUIRE(px > 0 && n > 0, "SAC grid: the virtual DM is empty (", px, " px, ", n, " actuators)");
  STREHL_REQUIRE(int64_t(vdm.mask.size()) == plane(), "SAC grid: mask of ", vdm.mask.size(), " cells for a ", px,
                 " x ", px, " grid");
  STREHL_REQUIRE(tt2pzt.rows() == n && tt2pzt.cols() == 2, "SAC grid: tt2pzt is ", tt2pzt.rows(), " x ", tt2pzt.cols(),
                 ", expected ", n, " x 2");
  std::vector<int> actuator_at(size_t(plane()), -1);
  for (int a = 0; a < n; ++a) {
    const int c = vdm.cell[a];
    STREHL_REQUIRE(c >= 0 && c < plane() && vdm.mask[c] && actuator_at[c] < 0, "SAC grid: actuator ", a, " has cell ", c,
                   ", off the mask or shared");
    actuator_at[c] = a;
  }
  // Only cells inside the grid that hold an actuator count as neighbours (no wrap at the edges).
  const int step_row[kGridNeighbours] = {-1, 1, 0, 0}, step_col[kGridNeighbours] = {0, 0, -1, 1};
  std::vector<int> neighbours(size_t(n) * kGridNeighbours, -1);
  std::vector<float> mask(size_t(plane()), 0.f), t2p(size_t(2) * n);
  for (int a = 0; a < n; ++a) {
    const int row = vdm.cell[a] / px, col = vdm.cell[a] % px;
    for (int k = 0; k < kGridNeighbours; ++k) {
      const int r = row + step_row[k], c = col + step_col[k];
      if (r >= 0 && r < px && c >= 0 && c < px) neighbours[size_t(a) * kGridNeighbours + k] = actuator_at[r * px + c];
    }
    mask[vdm.cell[a]] = 1.f;
    t2p[a] = float(tt2pzt(a, 0));
    t2p[n + a] = float(tt2pzt(a, 1));
  }
  cell_ = Buffer<int>::from_host(ctx, {n}, vdm.cell);
  actuator_at_ = Buffer<int>::from_host(ctx, {px, px}, actuator_at);
  neighbours_ = Buffer<int>::from_host(ctx, {n, kGridNeighbours}, neighbours);
  tt2pzt_ = Buffer<float>::from_host(ctx, {2, n}, t2p);
  mask_ = Buffer<float>::from_host(ctx, {px, px}, mask);
}

SacGrid::SacGrid(const Context& ctx, const Calibration& calibration)
    : SacGrid(ctx, calibration.vdm, calibration.tt_projectors.tt2pzt) {}

}  // namespace strehl
