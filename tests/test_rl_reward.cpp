// The SAC reward map and neighbour penalty: hand-computed cases on a 5 x 5 grid (grid edges, masked
// neighbours, the one-sided rule, ties broken up / down / left / right) and a 3 x 3 grid of isolated
// and diagonal actuators; an independent CPU reference on 2-D arrays over the small system's grid
// (random and tie-heavy integer commands); and GPU against CPU (skips without a GPU).
#include <array>
#include <cmath>

#include "rl/sac_grid.h"
#include "rl/sac_reward.h"
#include "tests/rl_inputs.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

using testing::actuator_on;
using testing::five_by_five;
using testing::GridInputs;

struct RewardRun {
  std::vector<float> map, means;
};

RewardRun run_reward(const Context& ctx, const GridInputs& g, int envs, const std::vector<float>& z,
                     const std::vector<float>& command, SacRewardConfig config = {}) {
  SacGrid grid(ctx, g.vdm, g.tt2pzt);
  SacReward reward(grid, envs, config);
  const int total = grid.actuators() + 2;
  auto d_z = Buffer<float>::from_host(ctx, {envs, total}, z);
  auto d_c = Buffer<float>::from_host(ctx, {envs, total}, command);
  Buffer<float> map(ctx, {envs, grid.px(), grid.px()}), means(ctx, {envs, kSacRewardTerms});
  reward.compute(d_z.data(), d_c.data(), map.data(), means.data());
  return {map.download(), means.download()};
}

// An HDDM command given on the grid (rows of the 5 x 5, masked cells ignored) as env 0's command
// vector, TT 0.
std::vector<float> command_from_grid(const GridInputs& g, const std::vector<float>& grid) {
  const int n = int(g.vdm.cell.size());
  std::vector<float> c(size_t(n) + 2, 0.f);
  for (int a = 0; a < n; ++a) c[a] = grid[g.vdm.cell[a]];
  return c;
}

// The penalty p on the 5 x 5 grid from a reward run with reward_scale 0 and penalty_weight 1.
std::vector<float> penalty_of(const std::vector<float>& command_grid) {
  auto ctx = testing::cpu_context();
  const auto g = five_by_five();
  const auto c = command_from_grid(g, command_grid);
  const auto run = run_reward(*ctx, g, 1, std::vector<float>(c.size(), 0.f), c, {0.0, 1.0, 1600.0});
  std::vector<float> p(run.map.size());
  for (size_t i = 0; i < p.size(); ++i) p[i] = -run.map[i];
  return p;
}

void expect_grid(const std::vector<float>& got, const std::vector<float>& expected, const char* what) {
  ASSERT_EQ(got.size(), expected.size());
  for (size_t i = 0; i < got.size(); ++i)
    EXPECT_NEAR(got[i], expected[i], 1e-5 * (1 + std::fabs(expected[i]))) << what << ": row " << i / 5 << " col " << i % 5;
}

TEST(SacReward, DefaultsAreTheReadmeValues) {
  SacRewardConfig c;
  EXPECT_EQ(c.reward_scale, 10.0);
  EXPECT_EQ(c.penalty_weight, 1e-5);
  EXPECT_EQ(c.divisor_px, 1600.0);
}

TEST(SacReward, ResidualTermIsHandComputed) {
  auto ctx = testing::cpu_context();
  const auto g = five_by_five();
  const int n = 20;
  std::vector<float> z(n + 2, 0.f), command(n + 2, 0.f);
  z[actuator_on(g.vdm, 2, 3)] = 4.f;
  z[n] = 10.f;
  z[n + 1] = -5.f;
  const auto run = run_reward(*ctx, g, 1, z, command);
  // R = z_hddm + 0.1 (col - 2) 10 - 0.1 (row - 2) 5.
  EXPECT_FLOAT_EQ(run.map[2 * 5 + 3], -0.15625f);    // R = 4 + 1 = 5 V: -10 x 25 / 1600
  EXPECT_FLOAT_EQ(run.map[1 * 5 + 0], -0.0140625f);  // R = -2 + 0.5 = -1.5 V
  EXPECT_NEAR(run.map[0 * 5 + 1], 0.f, 1e-12);       // R = -1 + 1 = 0
  double total = 0, tt = 0;
  for (int row = 0; row < 5; ++row)
    for (int col = 0; col < 5; ++col) {
      const float got = run.map[row * 5 + col];
      if (!g.vdm.mask[row * 5 + col]) {
        EXPECT_EQ(got, 0.f) << "masked cell " << row << ", " << col;
        continue;
      }
      const double t = (col - 2) - 0.5 * (row - 2), h = (row == 2 && col == 3) ? 4 : 0;
      EXPECT_NEAR(got, -10 * (h + t) * (h + t) / 1600, 1e-7) << row << ", " << col;
      total += -10 * (h + t) * (h + t) / 1600;
      tt += -10 * t * t / 1600;
    }
  EXPECT_NEAR(run.means[reward_total], total / 20, 1e-7);
  EXPECT_NEAR(run.means[reward_hddm], -10.0 * 16 / 1600 / 20, 1e-7);
  EXPECT_NEAR(run.means[reward_tt], tt / 20, 1e-7);
  EXPECT_EQ(run.means[reward_penalty], 0.f);
}

TEST(SacReward, PenaltySkipsMaskedAndOffGridNeighbours) {
  // (0, 1) = 5 has the edge above, a masked corner left and 5 V below and right: p = 0, where a zero
  // read off the mask or a wrap would give 25. (0, 2) and (1, 1) see 0 V neighbours: p = 25.
  std::vector<float> c(25, 0.f), expected(25, 0.f);
  c[0 * 5 + 1] = c[0 * 5 + 2] = c[1 * 5 + 1] = 5.f;
  expected[0 * 5 + 2] = expected[1 * 5 + 1] = 25.f;
  expect_grid(penalty_of(c), expected, "edges and mask");
  // The mean: 50 V^2 over 20 actuators, x penalty_weight.
  auto ctx = testing::cpu_context();
  const auto g = five_by_five();
  const auto cmd = command_from_grid(g, c);
  const auto run = run_reward(*ctx, g, 1, std::vector<float>(cmd.size(), 0.f), cmd, {10.0, 1e-3, 1600.0});
  EXPECT_NEAR(run.means[reward_penalty], 1e-3 * 50 / 20, 1e-9);
  EXPECT_NEAR(run.means[reward_total], -1e-3 * 50 / 20, 1e-9);
}

TEST(SacReward, PenaltyIsOneSided) {
  // (3, 1) = -3 next to (3, 2) = 1: j* of (3, 1) is (3, 2) (16 V^2) and |-3| > |1|: p = 16.
  // j* of (3, 2) is (3, 1), and |1| < |-3|: p = 0, although its other neighbours are 0 V.
  std::vector<float> c(25, 0.f), expected(25, 0.f);
  c[3 * 5 + 1] = -3.f;
  c[3 * 5 + 2] = 1.f;
  expected[3 * 5 + 1] = 16.f;
  expect_grid(penalty_of(c), expected, "one-sided");
}

TEST(SacReward, PenaltyTieTakesTheFirstNeighbourUpDownLeftRight) {
  // (1, 2) = 1 with up -0.5 and left 2.5: both 2.25 V^2 from it, (1, 3) = 1 on the right, the masked
  // centre below. Up is first: |1| > |-0.5|, p = 2.25. Swapped (up 2.5, left -0.5): up is still first,
  // |1| < |2.5|, p = 0 (left would give 2.25).
  std::vector<float> c(25, 0.f), expected(25, 0.f);
  c[1 * 5 + 2] = 1.f;
  c[1 * 5 + 3] = 1.f;
  c[0 * 5 + 2] = -0.5f;
  c[1 * 5 + 1] = 2.5f;
  expected[1 * 5 + 2] = 2.25f;
  expected[1 * 5 + 1] = 6.25f;  // 2.5 against its 0 V neighbour up (first of three 6.25s)
  expected[1 * 5 + 3] = 1.f;    // 1 against 0 V up (first of three 1s)
  expect_grid(penalty_of(c), expected, "tie, up first");
  std::swap(c[0 * 5 + 2], c[1 * 5 + 1]);
  std::fill(expected.begin(), expected.end(), 0.f);
  expected[0 * 5 + 2] = 6.25f;  // 2.5 against 0 V left (6.25 left and right beat 2.25 below)
  expected[1 * 5 + 3] = 1.f;
  expect_grid(penalty_of(c), expected, "tie swapped");
  // Down before right: (3, 1) = 1 with down 2.5 and right -0.5 (left 1, up 1: no difference).
  std::fill(c.begin(), c.end(), 0.f);
  c[3 * 5 + 1] = c[3 * 5 + 0] = c[2 * 5 + 1] = 1.f;
  c[4 * 5 + 1] = 2.5f;
  c[3 * 5 + 2] = -0.5f;
  EXPECT_EQ(penalty_of(c)[3 * 5 + 1], 0.f);  // j* = down (2.5): |1| < 2.5
  // The other pairs, each tie at 2.25 V^2 from a 1 V actuator whose other neighbours are 1 V: the
  // first of the pair is -0.5 V (p = 2.25), the second 2.5 V (p = 0 had it been first).
  struct Tie {
    int row, col, first_row, first_col, second_row, second_col;
  };
  const Tie ties[] = {{3, 3, 2, 3, 4, 3},   // up before down
                      {1, 1, 2, 1, 1, 0},   // down before left
                      {3, 2, 3, 1, 3, 3}};  // left before right
  for (const Tie& t : ties) {
    std::fill(c.begin(), c.end(), 1.f);
    c[t.first_row * 5 + t.first_col] = -0.5f;
    c[t.second_row * 5 + t.second_col] = 2.5f;
    EXPECT_FLOAT_EQ(penalty_of(c)[t.row * 5 + t.col], 2.25f) << "actuator " << t.row << ", " << t.col;
  }
}

TEST(SacReward, IsolatedAndDiagonalActuatorsHaveNoNeighbours) {
  // 3 x 3: (0, 0), (0, 2), (1, 1), (2, 0), (2, 1). Only (1, 1)-(2, 1) and (2, 0)-(2, 1) touch.
  GridInputs g;
  g.vdm.size = 3;
  g.vdm.mask.assign(9, 0);
  for (int cell : {0, 2, 4, 6, 7}) {
    g.vdm.cell.push_back(cell);
    g.vdm.mask[cell] = 1;
  }
  g.tt2pzt = Eigen::MatrixXd::Zero(5, 2);
  const std::vector<float> c = {5.f, -7.f, 2.f, 9.f, 0.f, 0.f, 0.f};
  auto ctx = testing::cpu_context();
  const auto run = run_reward(*ctx, g, 1, std::vector<float>(7, 0.f), c, {0.0, 1.0, 1600.0});
  const std::vector<float> expected = {0, 0, 0, 0, -4, 0, -81, 0, 0};
  for (int cell = 0; cell < 9; ++cell) EXPECT_FLOAT_EQ(run.map[cell], expected[cell]) << "cell " << cell;
}

// The definition again, on 2-D arrays: scatter, then look at the grid cells around each one in
// `order` (0 up, 1 down, 2 left, 3 right). Another order, or `first_of_ties` false (keep the last
// maximum), show that the data tells the tie rules apart.
RewardRun reference_reward(const GridInputs& g, int envs, const std::vector<float>& z, const std::vector<float>& command,
                           const SacRewardConfig& config, std::array<int, 4> order = {0, 1, 2, 3},
                           bool first_of_ties = true) {
  const int px = g.vdm.size, n = int(g.vdm.cell.size()), total = n + 2;
  const int step_row[4] = {-1, 1, 0, 0}, step_col[4] = {0, 0, -1, 1};
  RewardRun out{std::vector<float>(size_t(envs) * px * px, 0.f), std::vector<float>(size_t(envs) * 4, 0.f)};
  for (int e = 0; e < envs; ++e) {
    std::vector<double> h(px * px, 0), t(px * px, 0), c(px * px, 0);
    for (int a = 0; a < n; ++a) {
      const int cell = g.vdm.cell[a];
      const float* ze = z.data() + e * total;
      h[cell] = ze[a];
      t[cell] = g.tt2pzt(a, 0) * ze[n] + g.tt2pzt(a, 1) * ze[n + 1];
      c[cell] = command[e * total + a];
    }
    double sums[4] = {0, 0, 0, 0};
    for (int row = 0; row < px; ++row)
      for (int col = 0; col < px; ++col) {
        const int i = row * px + col;
        if (!g.vdm.mask[i]) continue;
        double best = -1, p = 0;
        for (int k : order) {
          const int r = row + step_row[k], q = col + step_col[k];
          if (r < 0 || r >= px || q < 0 || q >= px || !g.vdm.mask[r * px + q]) continue;
          const double d2 = (c[i] - c[r * px + q]) * (c[i] - c[r * px + q]);
          if (d2 > best || (!first_of_ties && d2 == best)) {
            best = d2;
            p = std::fabs(c[i]) > std::fabs(c[r * px + q]) ? d2 : 0;
          }
        }
        const double k = config.reward_scale / config.divisor_px, R = h[i] + t[i];
        const double r = -k * R * R - config.penalty_weight * p;
        out.map[e * px * px + i] = float(r);
        sums[0] += r;
        sums[1] += -k * h[i] * h[i];
        sums[2] += -k * t[i] * t[i];
        sums[3] += config.penalty_weight * p;
      }
    for (int k = 0; k < 4; ++k) out.means[e * 4 + k] = float(sums[k] / n);
  }
  return out;
}

// Envs 0 and 1: Gaussian commands, 20 V rms; envs 2 .. 31: 0, 1 or 2 V. A 1 V actuator then sees only
// differences of 0 or 1 V, so ties decide its penalty often: even for the last pair in the order
// (left, right: up and down must be 1 V too) ~0.8% of actuators, ~18 of the 2280 here. z Gaussian,
// 5 V rms.
constexpr int kEnvs = 32, kGaussianEnvs = 2;
struct RewardInputs {
  std::vector<float> z, command;
};
RewardInputs small_system_inputs(int n) {
  const size_t total = size_t(n) + 2;
  RewardInputs in{testing::random_volts(kEnvs * total, 11, 5.f), testing::random_volts(kEnvs * total, 12, 20.f)};
  const auto integers = testing::random_integer_volts((kEnvs - kGaussianEnvs) * total, 13, 0, 2);
  std::copy(integers.begin(), integers.end(), in.command.begin() + kGaussianEnvs * total);
  return in;
}

double max_abs_difference(const std::vector<float>& a, const std::vector<float>& b) {
  double d = 0;
  for (size_t i = 0; i < a.size(); ++i) d = std::max(d, std::fabs(double(a[i]) - double(b[i])));
  return d;
}

TEST(SacReward, MatchesAnIndependentReferenceOnTheSmallSystem) {
  auto ctx = testing::cpu_context();
  const auto g = testing::small_system_grid();
  const int n = int(g.vdm.cell.size());
  const auto in = small_system_inputs(n);
  for (const SacRewardConfig config : {SacRewardConfig{}, SacRewardConfig{3.0, 1e-2, 1600.0}}) {
    const auto got = run_reward(*ctx, g, kEnvs, in.z, in.command, config);
    const auto ref = reference_reward(g, kEnvs, in.z, in.command, config);
    double scale = 0;
    for (float v : ref.map) scale = std::max(scale, double(std::fabs(v)));
    EXPECT_LT(max_abs_difference(got.map, ref.map), 1e-5 * scale) << "penalty weight " << config.penalty_weight;
    EXPECT_LT(testing::relative_l2(got.means, ref.means), 1e-5) << "penalty weight " << config.penalty_weight;
    for (int e = 0; e < kEnvs; ++e) EXPECT_GT(ref.means[e * 4 + reward_penalty], 0.f) << "env " << e;
  }
  // On the integer envs the implementation equals the reference exactly (integer arithmetic), and
  // any other tie rule would give another penalty map there.
  const SacRewardConfig penalty_only{0.0, 1.0, 1600.0};
  const size_t plane = size_t(g.vdm.size) * g.vdm.size;
  auto integer_envs = [&](const std::vector<float>& map) {
    return std::vector<float>(map.begin() + kGaussianEnvs * plane, map.end());
  };
  const auto expected = integer_envs(reference_reward(g, kEnvs, in.z, in.command, penalty_only).map);
  EXPECT_EQ(integer_envs(run_reward(*ctx, g, kEnvs, in.z, in.command, penalty_only).map), expected);
  const std::array<int, 4> other_orders[] = {{1, 0, 2, 3}, {0, 2, 1, 3}, {0, 1, 3, 2}, {2, 3, 0, 1}};
  for (const auto& order : other_orders)
    EXPECT_GT(max_abs_difference(integer_envs(reference_reward(g, kEnvs, in.z, in.command, penalty_only, order).map),
                                 expected),
              0.5)
        << "order " << order[0] << order[1] << order[2] << order[3];
  const auto last = reference_reward(g, kEnvs, in.z, in.command, penalty_only, {0, 1, 2, 3}, false);
  EXPECT_GT(max_abs_difference(integer_envs(last.map), expected), 0.5);
}

TEST(SacRewardParity, GpuMatchesCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  const auto g = testing::small_system_grid();
  const auto in = small_system_inputs(int(g.vdm.cell.size()));
  const auto on_cpu = run_reward(*cpu, g, kEnvs, in.z, in.command), on_gpu = run_reward(*gpu, g, kEnvs, in.z, in.command);
  EXPECT_LT(testing::relative_l2(on_gpu.map, on_cpu.map), testing::kParityFp32);
  EXPECT_LT(testing::relative_l2(on_gpu.means, on_cpu.means), testing::kParityReduction);
}

}  // namespace
}  // namespace strehl
