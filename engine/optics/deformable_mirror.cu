#include "engine/optics/deformable_mirror.h"

#include <cmath>

#include "kernels/launch.h"

namespace strehl {

DeformableMirror::DeformableMirror(const Context& ctx, const DmConfig& config, const Pupil& pupil)
    : ctx_(ctx), pupil_(pupil), config_(config) {
  const int n = config.actuators;
  pitch_px_ = pupil.pixels() / double(n - 1);
  sigma_px_ = pitch_px_ / std::sqrt(-2.0 * std::log(config.coupling));
  // Truncate the Gaussian where it has fallen to 1e-3 of its peak: beyond ~2.6 sigma for any coupling,
  // so the truncation step stays invisible next to the loop's residuals.
  support_px_ = sigma_px_ * std::sqrt(-2.0 * std::log(1e-3));
  // Candidate grid of (n + 4)^2 points centred on the pupil, then the geometric selection.
  const int candidates = n + 4;
  const double centre = pupil.centre();
  const double outer = ((n - 1) / 2.0 + config.margin_out) * pitch_px_;
  const double inner = ((n - 1) / 2.0 * pupil.obstruction() - config.margin_in) * pitch_px_;
  for (int j = 0; j < candidates; ++j)
    for (int i = 0; i < candidates; ++i) {
      double dx = (i - (candidates - 1) / 2.0) * pitch_px_, dy = (j - (candidates - 1) / 2.0) * pitch_px_;
      double r = std::hypot(dx, dy);
      if (r <= outer && r >= inner) actuators_.push_back({centre + dx, centre + dy, i - 2, j - 2});
    }
  build_operator();
}

double DeformableMirror::influence(int a, int x, int y) const {
  const Actuator& act = actuators_[a];
  double d2 = (x - act.x_px) * (x - act.x_px) + (y - act.y_px) * (y - act.y_px);
  if (d2 > support_px_ * support_px_) return 0.0;
  return config_.um_per_volt * std::exp(-d2 / (2 * sigma_px_ * sigma_px_));
}

void DeformableMirror::select(const std::vector<int>& keep) {
  std::vector<Actuator> kept;
  for (int a : keep) {
    STREHL_REQUIRE(a >= 0 && a < actuator_count(), "actuator index ", a, " out of range 0..", actuator_count() - 1);
    kept.push_back(actuators_[a]);
  }
  actuators_ = std::move(kept);
  build_operator();
}

void DeformableMirror::build_operator() {
  // Pixel-major CSR so that the apply kernel is a gather with no atomics (as COMPASS does).
  const int P = pupil_.pixels();
  const auto& mask = pupil_.host_mask();
  std::vector<std::vector<std::pair<int, float>>> by_pixel(static_cast<std::size_t>(P) * P);
  const int reach = static_cast<int>(std::ceil(support_px_));
  for (int a = 0; a < actuator_count(); ++a) {
    const Actuator& act = actuators_[a];
    int x0 = std::max(0, int(std::floor(act.x_px)) - reach), x1 = std::min(P - 1, int(std::ceil(act.x_px)) + reach);
    int y0 = std::max(0, int(std::floor(act.y_px)) - reach), y1 = std::min(P - 1, int(std::ceil(act.y_px)) + reach);
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) {
        std::size_t p = static_cast<std::size_t>(y) * P + x;
        if (mask[p] == 0.f) continue;
        double w = influence(a, x, y);
        if (w > 0) by_pixel[p].push_back({a, float(w)});
      }
  }
  std::vector<int> pixel_index, row_start{0}, entry_actuator;
  std::vector<float> entry_weight;
  for (std::size_t p = 0; p < by_pixel.size(); ++p) {
    if (mask[p] == 0.f) continue;
    pixel_index.push_back(int(p));
    for (auto& [a, w] : by_pixel[p]) {
      entry_actuator.push_back(a);
      entry_weight.push_back(w);
    }
    row_start.push_back(int(entry_actuator.size()));
  }
  rows_ = int64_t(pixel_index.size());
  pixel_index_ = Buffer<int>::from_host(ctx_, {rows_}, pixel_index);
  row_start_ = Buffer<int>::from_host(ctx_, {rows_ + 1}, row_start);
  entry_actuator_ = Buffer<int>::from_host(ctx_, {int64_t(entry_actuator.size())}, entry_actuator);
  entry_weight_ = Buffer<float>::from_host(ctx_, {int64_t(entry_weight.size())}, entry_weight);
}

// Napkin: ~3.5M (pixel, actuator) entries for the paper HDDM, 28 MB of index + weight. Each thread
// takes one pupil pixel for up to 8 environments, so the entries are read envs/8 times, not envs
// times; ~3.5M FMAs per environment. The per-env summation order is the same on both drivers.
void DeformableMirror::add_opd(const float* commands_v, int envs, float* opd_um) const {
  constexpr int kEnvsPerThread = 8;
  const int* pixel_index = pixel_index_.data();
  const int* row_start = row_start_.data();
  const int* entry_actuator = entry_actuator_.data();
  const float* entry_weight = entry_weight_.data();
  const int64_t rows = rows_, plane = int64_t(pupil_.pixels()) * pupil_.pixels();
  const int n = actuator_count();
  const int64_t groups = (envs + kEnvsPerThread - 1) / kEnvsPerThread;
  for_each(ctx_, rows * groups, [=] STREHL_HD(int64_t i) {
    const int64_t g = i / rows, r = i - g * rows;
    const int e0 = int(g) * kEnvsPerThread, count = envs - e0 < kEnvsPerThread ? envs - e0 : kEnvsPerThread;
    float acc[kEnvsPerThread] = {0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f};
    for (int k = row_start[r]; k < row_start[r + 1]; ++k) {
      const float w = entry_weight[k];
      const float* c = commands_v + int64_t(e0) * n + entry_actuator[k];
#if defined(__CUDACC__)
#pragma unroll
#endif
      for (int j = 0; j < kEnvsPerThread; ++j)
        if (j < count) acc[j] += w * c[int64_t(j) * n];
    }
    for (int j = 0; j < count; ++j) opd_um[(e0 + j) * plane + pixel_index[r]] += acc[j];
  });
}

}  // namespace strehl
