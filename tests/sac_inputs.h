// Inputs shared by the SAC network and update tests: a 6 x 6 actuator mask, tiny network widths,
// and host copies of device arrays.
#pragma once
#include <vector>

#include "engine/core/buffer.h"

namespace strehl::testing {

constexpr int kSacGrid = 6;
constexpr int kSacChannels = 3;  // state channels of the tiny networks (the paper has 10)

// Row r, column c of the 6 x 6 grid: the four corners and cell (2, 3) off the mask; 31 valid.
inline std::vector<float> sac_mask() {
  std::vector<float> m(kSacGrid * kSacGrid, 1.f);
  for (int r : {0, kSacGrid - 1})
    for (int c : {0, kSacGrid - 1}) m[r * kSacGrid + c] = 0.f;
  m[2 * kSacGrid + 3] = 0.f;
  return m;
}
constexpr int kSacValid = kSacGrid * kSacGrid - 5;

inline std::vector<float> to_host(const Context& ctx, const float* p, int64_t n) {
  std::vector<float> h(size_t(n > 0 ? n : 0));
  ctx.copy_to_host(h.data(), p, h.size() * sizeof(float));
  return h;
}

}  // namespace strehl::testing
