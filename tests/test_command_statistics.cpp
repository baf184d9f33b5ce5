// train-rl's action_rms_v, tt_action_rms_v and clipped_fraction (rl/command_statistics.h): a hand-worked two-frame
// window of two envs, and GPU against CPU (skips without a GPU).
#include <cmath>

#include "engine/core/buffer.h"
#include "rl/command_statistics.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

// 2 envs of 3 HDDM actuators + 2 TT entries, clip 10 V, two frames.
std::vector<float> two_frames(const Context& ctx) {
  const int envs = 2, n = 3;
  auto sums = Buffer<float>::zeros(ctx, {envs, kCommandStatistics});
  // frame 1: env 0 acts (1, 2, 0 | 0, 2): 5 V^2 on the HDDM, 4 on TT; two HDDM commands at the clip (10,
  // -10), 5 is not, and the TT entries (99, -99) never count. env 1 does not act; one command past the clip (-11).
  auto action = Buffer<float>::from_host(ctx, {envs, n + 2}, {1, 2, 0, 0, 2, 0, 0, 0, 0, 0});
  auto command = Buffer<float>::from_host(ctx, {envs, n + 2}, {10, -10, 5, 99, -99, 0, 0, -11, 0, 0});
  add_command_statistics(ctx, envs, n, 10.0, action.data(), command.data(), sums.data());
  // frame 2: env 0 acts (3, 0, 0 | 0, 0): 9 V^2 on the HDDM, its commands inside the clip; env 1 all three at it.
  action = Buffer<float>::from_host(ctx, {envs, n + 2}, {3, 0, 0, 0, 0, 0, 0, 0, 0, 0});
  command = Buffer<float>::from_host(ctx, {envs, n + 2}, {9.5f, 0, 0, 0, 0, 10, 10, -10, 0, 0});
  add_command_statistics(ctx, envs, n, 10.0, action.data(), command.data(), sums.data());
  return sums.download();
}

TEST(CommandStatistics, HandWorkedWindow) {
  const std::vector<float> sums = two_frames(*testing::cpu_context());
  ASSERT_EQ(sums.size(), 6u);
  EXPECT_EQ(sums[0], 14.f);  // 5 + 9 V^2
  EXPECT_EQ(sums[1], 4.f);
  EXPECT_EQ(sums[2], 2.f);
  EXPECT_EQ(sums[3], 0.f);
  EXPECT_EQ(sums[4], 0.f);
  EXPECT_EQ(sums[5], 4.f);  // 1 + 3
  const CommandStatistics e0 = command_statistics(sums.data(), 3, 2), e1 = command_statistics(sums.data() + 3, 3, 2);
  EXPECT_DOUBLE_EQ(e0.action_rms_v, std::sqrt(14.0 / 2 / 3));  // over 2 frames and the 3 HDDM entries
  EXPECT_DOUBLE_EQ(e0.tt_action_rms_v, 1.0);                   // sqrt(4 / 2 frames / 2 entries)
  EXPECT_DOUBLE_EQ(e0.clipped_fraction, 2.0 / 2 / 3);
  EXPECT_DOUBLE_EQ(e1.action_rms_v, 0.0);
  EXPECT_DOUBLE_EQ(e1.tt_action_rms_v, 0.0);
  EXPECT_DOUBLE_EQ(e1.clipped_fraction, 4.0 / 2 / 3);
}

TEST(CommandStatisticsParity, GpuEqualsCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  EXPECT_EQ(two_frames(*gpu), two_frames(*testing::cpu_context()));
}

}  // namespace
}  // namespace strehl
