#include "engine/calibration/grid_map.h"

#include "kernels/launch.h"

namespace strehl {

GridMap::GridMap(const Context& ctx, const VirtualDm& vdm, int out_px)
    : ctx_(ctx), actuators_(int(vdm.cell.size())), out_px_(out_px), pad_px_((out_px - vdm.size) / 2) {
  STREHL_REQUIRE(vdm.size > 0 && vdm.size <= out_px, "the ", vdm.size, " x ", vdm.size, " virtual DM does not fit a ",
                 out_px, " px frame");
  std::vector<int> cells;
  for (int c : vdm.cell) cells.push_back((c / vdm.size + pad_px_) * out_px + c % vdm.size + pad_px_);
  cells_ = Buffer<int>::from_host(ctx, {actuators_}, cells);
}

void GridMap::scatter(const float* values, int envs, float* out) const {
  ctx_.fill_zero(out, sizeof(float) * size_t(envs) * out_px_ * out_px_);
  const int n = actuators_;
  const int64_t plane = int64_t(out_px_) * out_px_;
  const int* cells = cells_.data();
  for_each(ctx_, int64_t(envs) * n, [=] STREHL_HD(int64_t i) {
    const int64_t e = i / n;
    out[e * plane + cells[i % n]] = values[i];
  });
}

void GridMap::gather(const float* grid, int envs, float* values) const {
  const int n = actuators_;
  const int64_t plane = int64_t(out_px_) * out_px_;
  const int* cells = cells_.data();
  for_each(ctx_, int64_t(envs) * n, [=] STREHL_HD(int64_t i) {
    const int64_t e = i / n;
    values[i] = grid[e * plane + cells[i % n]];
  });
}

}  // namespace strehl
