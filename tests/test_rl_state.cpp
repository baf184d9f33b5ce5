// The SAC grid and state builder: the neighbour table and mask of a hand-made 5 x 5 grid, the state's
// channel order, 10 V normalisation and zeros off the mask, the 4-frame command history (zero at
// reset, oldest dropped), and GPU against CPU on the small system's grid (skips without a GPU).
#include "engine/core/error.h"
#include "rl/sac_grid.h"
#include "rl/sac_state.h"
#include "tests/rl_inputs.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

using testing::actuator_on;
using testing::download;
using testing::five_by_five;

TEST(RlGrid, NeighboursMaskAndProjectorsOfTheFiveByFive) {
  auto ctx = testing::cpu_context();
  const auto g = five_by_five();
  SacGrid grid(*ctx, g.vdm, g.tt2pzt);
  ASSERT_EQ(grid.actuators(), 20);
  ASSERT_EQ(grid.px(), 5);
  const auto neighbours = download(*ctx, grid.neighbours(), 20 * 4);
  const auto actuator_at = download(*ctx, grid.actuator_at(), 25);
  const auto mask = download(*ctx, grid.mask(), 25);
  const auto tt2pzt = download(*ctx, grid.tt2pzt(), 40);
  auto nb = [&](int row, int col, int k) { return neighbours[actuator_on(g.vdm, row, col) * 4 + k]; };
  // (0, 1): the grid edge above, a masked corner to the left.
  EXPECT_EQ(nb(0, 1, neighbour_up), -1);
  EXPECT_EQ(nb(0, 1, neighbour_down), actuator_on(g.vdm, 1, 1));
  EXPECT_EQ(nb(0, 1, neighbour_left), -1);
  EXPECT_EQ(nb(0, 1, neighbour_right), actuator_on(g.vdm, 0, 2));
  // (2, 1) and (2, 3) face the masked centre; (2, 4) has the grid edge on its right (no wrap to (3, 0)).
  EXPECT_EQ(nb(2, 1, neighbour_right), -1);
  EXPECT_EQ(nb(2, 3, neighbour_left), -1);
  EXPECT_EQ(nb(2, 4, neighbour_right), -1);
  EXPECT_EQ(nb(2, 4, neighbour_left), actuator_on(g.vdm, 2, 3));
  EXPECT_EQ(nb(1, 2, neighbour_down), -1);
  EXPECT_EQ(nb(3, 2, neighbour_up), -1);
  EXPECT_EQ(nb(3, 2, neighbour_down), actuator_on(g.vdm, 4, 2));
  int on_mask = 0;
  for (int c = 0; c < 25; ++c) {
    EXPECT_EQ(actuator_at[c], actuator_on(g.vdm, c / 5, c % 5)) << "cell " << c;
    EXPECT_EQ(mask[c], actuator_at[c] >= 0 ? 1.f : 0.f) << "cell " << c;
    on_mask += mask[c] > 0;
  }
  EXPECT_EQ(on_mask, 20);
  // Row 0 is the tip column of tt2pzt, row 1 the tilt column.
  const int a = actuator_on(g.vdm, 4, 3);
  EXPECT_FLOAT_EQ(tt2pzt[a], 0.1f);
  EXPECT_FLOAT_EQ(tt2pzt[20 + a], 0.2f);
}

TEST(RlGrid, RejectsProjectorsOfAnotherShape) {
  auto ctx = testing::cpu_context();
  const auto g = five_by_five();
  EXPECT_THROW(SacGrid(*ctx, g.vdm, Eigen::MatrixXd::Zero(19, 2)), Error);
  EXPECT_THROW(SacGrid(*ctx, g.vdm, Eigen::MatrixXd::Zero(20, 3)), Error);
}

// C_t of env e: HDDM[a] = 100 (t + 1) + a + 1000 e, TT = (10 (t + 1) + 100 e, -20 (t + 1) - 100 e).
std::vector<float> command(int envs, int n, int t) {
  std::vector<float> c(size_t(envs) * (n + 2));
  for (int e = 0; e < envs; ++e) {
    float* row = c.data() + e * (n + 2);
    for (int a = 0; a < n; ++a) row[a] = float(100 * (t + 1) + a + 1000 * e);
    row[n] = float(10 * (t + 1) + 100 * e);
    row[n + 1] = float(-20 * (t + 1) - 100 * e);
  }
  return c;
}

// z of env e: HDDM[a] = 7 + a + 50 e, TT = (3 + e, -4 - e).
std::vector<float> residual(int envs, int n) {
  std::vector<float> z(size_t(envs) * (n + 2));
  for (int e = 0; e < envs; ++e) {
    float* row = z.data() + e * (n + 2);
    for (int a = 0; a < n; ++a) row[a] = float(7 + a + 50 * e);
    row[n] = float(3 + e);
    row[n + 1] = float(-4 - e);
  }
  return z;
}

struct StateRun {
  std::vector<float> state, history;
};

// Pushes C_first .. C_last (inclusive) then builds with `z`, all on ctx.
StateRun run_state(const Context& ctx, const testing::GridInputs& g, int envs, int first, int last,
                   const std::vector<float>& z) {
  SacGrid grid(ctx, g.vdm, g.tt2pzt);
  SacState builder(grid, envs);
  const int n = grid.actuators();
  for (int t = first; t <= last; ++t) {
    auto c = Buffer<float>::from_host(ctx, {envs, n + 2}, command(envs, n, t));
    builder.push(c.data());
  }
  auto d_z = Buffer<float>::from_host(ctx, {envs, n + 2}, z);
  Buffer<float> state(ctx, {envs, kSacStateChannels, grid.px(), grid.px()});
  builder.build(d_z.data(), state.data());
  return {state.download(), download(ctx, builder.history(), size_t(envs) * 4 * (n + 2))};
}

TEST(SacState, ChannelOrderAndNormalisation) {
  auto ctx = testing::cpu_context();
  const auto g = five_by_five();
  const int envs = 2, n = 20, plane = 25;
  const auto z = residual(envs, n);
  const auto run = run_state(*ctx, g, envs, 0, 3, z);
  auto at = [&](int e, int channel, int row, int col) { return run.state[(e * 10 + channel) * plane + row * 5 + col]; };
  // Hand values at (0, 1), env 0, where tt2pzt = (-0.1, -0.2) and a = actuator index.
  const int a = actuator_on(g.vdm, 0, 1);
  EXPECT_FLOAT_EQ(at(0, 0, 0, 1), 0.3f);   // C_0 TT (10, -20): -1 + 4 = 3 V
  EXPECT_FLOAT_EQ(at(0, 1, 0, 1), 0.6f);   // C_1 TT (20, -40): 6 V
  EXPECT_FLOAT_EQ(at(0, 3, 0, 1), 1.2f);   // C_3 TT (40, -80): 12 V
  EXPECT_FLOAT_EQ(at(0, 4, 0, 1), (100.f + a) / 10.f);  // C_0 HDDM, the oldest
  EXPECT_FLOAT_EQ(at(0, 7, 0, 1), (400.f + a) / 10.f);  // C_3 HDDM, the latest
  EXPECT_FLOAT_EQ(at(0, 8, 0, 1), (7.f + a) / 10.f);    // z HDDM
  EXPECT_FLOAT_EQ(at(0, 9, 0, 1), 0.05f);               // z TT (3, -4): -0.3 + 0.8 = 0.5 V
  // Every channel of every env against the definition.
  for (int e = 0; e < envs; ++e)
    for (int b = 0; b < n; ++b) {
      const int row = g.vdm.cell[b] / 5, col = g.vdm.cell[b] % 5;
      const double tip = g.tt2pzt(b, 0), tilt = g.tt2pzt(b, 1);
      for (int t = 0; t < 4; ++t) {
        const auto c = command(envs, n, t);
        const float* ce = c.data() + e * (n + 2);
        EXPECT_NEAR(at(e, t, row, col), (tip * ce[n] + tilt * ce[n + 1]) / 10, 1e-5) << "env " << e << " t " << t;
        EXPECT_NEAR(at(e, 4 + t, row, col), ce[b] / 10.0, 1e-5) << "env " << e << " t " << t;
      }
      const float* ze = z.data() + e * (n + 2);
      EXPECT_NEAR(at(e, 8, row, col), ze[b] / 10.0, 1e-6);
      EXPECT_NEAR(at(e, 9, row, col), (tip * ze[n] + tilt * ze[n + 1]) / 10, 1e-6);
    }
}

TEST(SacState, ZeroOffTheMask) {
  auto ctx = testing::cpu_context();
  const auto g = five_by_five();
  const auto run = run_state(*ctx, g, 2, 0, 3, testing::random_volts(2 * 22, 1, 300.f));
  for (int e = 0; e < 2; ++e)
    for (int channel = 0; channel < 10; ++channel)
      for (int cell = 0; cell < 25; ++cell) {
        const float v = run.state[(e * 10 + channel) * 25 + cell];
        if (!g.vdm.mask[cell])
          EXPECT_EQ(v, 0.f) << "env " << e << " channel " << channel << " cell " << cell;
        else if (channel >= 4)  // HDDM channels: never 0 with these inputs
          EXPECT_NE(v, 0.f) << "env " << e << " channel " << channel << " cell " << cell;
      }
}

TEST(SacState, HistoryStartsAtZeroDropsTheOldestAndResets) {
  auto ctx = testing::cpu_context();
  const auto g = five_by_five();
  const int envs = 2, n = 20, total = n + 2;
  const std::vector<float> zero(size_t(envs) * total, 0.f);
  SacGrid grid(*ctx, g.vdm, g.tt2pzt);
  SacState builder(grid, envs);
  Buffer<float> state(*ctx, {envs, 10, 5, 5});
  auto d_zero = Buffer<float>::from_host(*ctx, {envs, total}, zero);
  auto build = [&] {
    builder.build(d_zero.data(), state.data());
    return state.download();
  };
  for (float v : build()) ASSERT_EQ(v, 0.f);
  auto push = [&](int t) {
    auto c = Buffer<float>::from_host(*ctx, {envs, total}, command(envs, n, t));
    builder.push(c.data());
  };
  push(0);
  const int cell = g.vdm.cell[5];
  auto s = build();
  for (int e = 0; e < envs; ++e) {
    for (int channel : {0, 1, 2, 4, 5, 6}) EXPECT_EQ(s[(e * 10 + channel) * 25 + cell], 0.f) << "channel " << channel;
    EXPECT_FLOAT_EQ(s[(e * 10 + 7) * 25 + cell], (100.f + 5 + 1000 * e) / 10);
    EXPECT_NE(s[(e * 10 + 3) * 25 + cell], 0.f);
  }
  for (int t = 1; t <= 4; ++t) push(t);  // five pushes: C_1 .. C_4 remain, oldest first
  s = build();
  const auto history = download(*ctx, builder.history(), size_t(envs) * 4 * total);
  for (int e = 0; e < envs; ++e)
    for (int slot = 0; slot < 4; ++slot) {
      EXPECT_FLOAT_EQ(s[(e * 10 + 4 + slot) * 25 + cell], (100.f * (slot + 2) + 5 + 1000 * e) / 10) << "slot " << slot;
      EXPECT_EQ(history[(e * 4 + slot) * total + n], float(10 * (slot + 2) + 100 * e)) << "slot " << slot;
    }
  builder.reset();
  for (float v : build()) ASSERT_EQ(v, 0.f);
}

TEST(SacStateParity, GpuMatchesCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  const auto g = testing::small_system_grid();
  const int envs = 3, n = int(g.vdm.cell.size());
  const auto z = testing::random_volts(size_t(envs) * (n + 2), 2, 30.f);
  const auto on_cpu = run_state(*cpu, g, envs, 0, 5, z), on_gpu = run_state(*gpu, g, envs, 0, 5, z);
  EXPECT_EQ(on_gpu.history, on_cpu.history);
  EXPECT_LT(testing::relative_l2(on_gpu.state, on_cpu.state), testing::kParityFp32);
}

}  // namespace
}  // namespace strehl
