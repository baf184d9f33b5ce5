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
    float squares = 0.f, clipped = 0.f;
    for (int j = 0; j < total; ++j) {
      const float a = action[e * total + j];
      squares = fmaf(a, a, squares);  // explicit, so that the host compiler sums the same bits as nvcc
      if (j < n && fabsf(command[e * total + j]) >= clip) clipped += 1.f;
    }
    sums[e * kCommandStatistics] += squares;
    sums[e * kCommandStatistics + 1] += clipped;
  });
}

CommandStatistics command_statistics(const float* env_sums, int n, int64_t frames) {
  const double k = double(std::max<int64_t>(frames, 1));
  return {std::sqrt(env_sums[0] / k / (n + 2)), env_sums[1] / k / n};
}

}  // namespace strehl
