// The shifted-view weight gradient (nn/shifted_weight_gradient.h) against the definition summed in
// double, for 1x1, 3x3 and 5x5 'same' kernels, several chunk counts (a chunk boundary inside a plane
// and inside the padding), accumulating into what dw held; other geometries are refused; on the GPU
// (the path STREHL_SHIFTED_WGRAD=1 takes in Conv2d) it follows the CPU (skips without a GPU).
#include <cmath>

#include "engine/core/buffer.h"
#include "engine/core/error.h"
#include "nn/shifted_weight_gradient.h"
#include "tests/nn_harness.h"
#include "tests/test_support.h"

namespace strehl::nn {
namespace {

std::vector<double> reference_gradient(const ShiftedWgradGeometry& g, const std::vector<float>& x,
                                       const std::vector<float>& dy, const std::vector<float>& dw0) {
  std::vector<double> dw(dw0.begin(), dw0.end());
  const int r = g.kernel;
  for (int k = 0; k < g.k; ++k)
    for (int c = 0; c < g.c; ++c)
      for (int ky = 0; ky < r; ++ky)
        for (int kx = 0; kx < r; ++kx) {
          double sum = 0;
          for (int n = 0; n < g.n; ++n)
            for (int i = 0; i < g.h; ++i)
              for (int j = 0; j < g.w; ++j) {
                const int y = i + ky - g.padding, xx = j + kx - g.padding;
                if (y < 0 || y >= g.h || xx < 0 || xx >= g.w) continue;
                sum += double(dy[((size_t(n) * g.k + k) * g.h + i) * g.w + j]) *
                       double(x[((size_t(n) * g.c + c) * g.h + y) * g.w + xx]);
              }
          dw[((size_t(k) * g.c + c) * r + ky) * r + kx] += sum;
        }
  return dw;
}

std::vector<float> shifted(const Context& ctx, const ShiftedWgradGeometry& g, const std::vector<float>& x,
                           const std::vector<float>& dy, const std::vector<float>& dw0, int splits) {
  auto bx = Buffer<float>::from_host(ctx, {int64_t(x.size())}, x);
  auto bdy = Buffer<float>::from_host(ctx, {int64_t(dy.size())}, dy);
  auto bdw = Buffer<float>::from_host(ctx, {int64_t(dw0.size())}, dw0);
  shifted_weight_gradient(ctx, g, bx.data(), bdy.data(), bdw.data(), splits);
  return bdw.download();
}

struct Case {
  ShiftedWgradGeometry g;
  std::vector<float> x, dy, dw0;
};
Case make_case(const ShiftedWgradGeometry& g, uint64_t seed) {
  const size_t taps = size_t(g.kernel) * g.kernel;
  return {g, testing::random_values(int64_t(g.n) * g.c * g.h * g.w, seed),
          testing::random_values(int64_t(g.n) * g.k * g.h * g.w, seed + 1),
          testing::random_values(int64_t(g.k) * g.c * taps, seed + 2)};
}

TEST(nnShiftedWgrad, MatchesTheDefinitionForEveryKernelAndSplit) {
  auto ctx = strehl::testing::cpu_context();
  for (const ShiftedWgradGeometry& g : {ShiftedWgradGeometry{3, 5, 4, 6, 7, 3, 1}, ShiftedWgradGeometry{2, 3, 2, 5, 5, 5, 2},
                                        ShiftedWgradGeometry{2, 4, 3, 4, 3, 1, 0}}) {
    const Case c = make_case(g, 11 + g.kernel);
    const std::vector<double> want = reference_gradient(g, c.x, c.dy, c.dw0);
    for (int splits : {1, 3, 7, 1000}) {
      const std::vector<float> got = shifted(*ctx, g, c.x, c.dy, c.dw0, splits);
      ASSERT_EQ(got.size(), want.size());
      double worst = 0;
      for (size_t i = 0; i < want.size(); ++i) worst = std::max(worst, std::abs(got[i] - want[i]) / (1 + std::abs(want[i])));
      EXPECT_LT(worst, 2e-5) << "kernel " << g.kernel << ", " << splits << " chunks";
    }
  }
}

TEST(nnShiftedWgrad, RefusesStridesOrPaddingItDoesNotTake) {
  auto ctx = strehl::testing::cpu_context();
  Buffer<float> x(*ctx, {64}), dy(*ctx, {64}), dw(*ctx, {64});
  EXPECT_THROW(shifted_weight_gradient(*ctx, {1, 1, 1, 4, 4, 3, 0}, x.data(), dy.data(), dw.data()), Error);
  EXPECT_THROW(shifted_weight_gradient(*ctx, {1, 1, 1, 4, 4, 4, 1}, x.data(), dy.data(), dw.data()), Error);
}

TEST(nnShiftedWgradParity, GpuFollowsTheCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  // the SAC trunk's hidden layer at a small batch (two chunks per SM on the GPU, one on the CPU)
  const ShiftedWgradGeometry g{4, 64, 64, 40, 40, 3, 1};
  const Case c = make_case(g, 5);
  const std::vector<float> on_gpu = shifted(*gpu, g, c.x, c.dy, c.dw0, 0), on_cpu = shifted(*cpu, g, c.x, c.dy, c.dw0, 0);
  EXPECT_LT(strehl::testing::relative_l2(on_gpu, on_cpu), 1e-6);
}

}  // namespace
}  // namespace strehl::nn
