#include "rl/command_statistics.h"

#include <algorithm>
#include <cmath>

#include "kernels/launch.h"

namespace strehl {

void add_command_statistics(const Context& ctx, int envs, int n, double clip_v, const float* action, const float* command,
                            float* sums) {
  const int total = n + 2;
  const float clip = float(clip_v);
  // One thread per env over its n + 2 entries (1258 on the paper system): a few microseconds once a
  // frame, off the critical path, and the same order (so the same sums) on the CPU and the GPU.
  for_each(ctx, envs, [=] STREHL_HD(int64_t e) {
    float hddm = 0.f, tt = 0.f, clipped = 0.f;
    for (int j = 0; j < total; ++j) {
      const float a = action[e * total + j];
      // explicit fmaf, so that the host compiler sums the same bits as nvcc
      if (j < n) {
        hddm = fmaf(a, a, hddm);
        if (fabsf(command[e * total + j]) >= clip) clipped += 1.f;
      } else {
        tt = fmaf(a, a, tt);
      }
    }
    sums[e * kCommandStatistics] += hddm;
    sums[e * kCommandStatistics + 1] += tt;
    sums[e * kCommandStatistics + 2] += clipped;
  });
}

CommandStatistics command_statistics(const float* env_sums, int n, int64_t frames) {
  const double k = double(std::max<int64_t>(frames, 1));
  return {std::sqrt(env_sums[0] / k / n), std::sqrt(env_sums[1] / k / 2), env_sums[2] / k / n};
}

}  // namespace strehl
