// The warp-a-row product (kernels/row_major_gemv.h; gemm_row_major's few columns on the GPU): against the CPU's GEMM
// on the loop's shapes and ragged ones, in each of its vector widths, and the cases it leaves to the GEMM.
#include "kernels/row_major_gemv.h"

#include "engine/core/buffer.h"
#include "engine/core/env_switch.h"
#include "engine/core/gemm.h"
#include "tests/nn_harness.h"

namespace strehl {
namespace {

using strehl::testing::relative_l2;

TEST(RowMajorGemv, LeavesTheCpuToTheGemm) {
  auto cpu = testing::cpu_context();
  std::vector<float> a(12, 1.f), x(4, 1.f), y(3, 0.f);
  EXPECT_FALSE(row_major_gemv(*cpu, 3, 1, 4, 1.f, a.data(), x.data(), 4, y.data(), 3));
  EXPECT_EQ(y, std::vector<float>(3, 0.f));
}

struct Shape {
  int m, n, k, ldx, ldy;
};

// The loop's action map (float4 rows) and modal filter (1258: float2 rows), an odd k (floats), a ragged row count
// (beyond the block's 8) with spare rows in x and y (float2: ldx even), four columns, and one row.
TEST(RowMajorGemvGpu, EqualsTheCpuGemm) {
  STREHL_GPU_OR_SKIP(gpu);
  if (!env_switch(kRowMajorGemv)) GTEST_SKIP() << "STREHL_ROW_MAJOR_GEMV=0: the products are cuBLAS's";
  auto cpu = testing::cpu_context();
  for (const Shape& s : {Shape{1258, 1, 1256, 1256, 1258}, Shape{1258, 1, 1258, 1258, 1258}, Shape{37, 2, 1027, 1027, 37},
                         Shape{29, 3, 1030, 1032, 31}, Shape{300, 4, 4100, 4100, 300}, Shape{1, 1, 5, 5, 1}}) {
    const std::string name = std::to_string(s.m) + " x " + std::to_string(s.k) + ", " + std::to_string(s.n) + " columns";
    const auto a = nn::testing::random_values(int64_t(s.m) * s.k, 3);
    const auto x = nn::testing::random_values(int64_t(s.ldx) * s.n, 4);
    std::vector<float> want(size_t(s.ldy) * s.n, 5.f);
    gemm(*cpu, Transpose::yes, Transpose::no, s.m, s.n, s.k, -0.7f, a.data(), s.k, x.data(), s.ldx, 0.f, want.data(), s.ldy);
    auto ga = Buffer<float>::from_host(*gpu, {int64_t(a.size())}, a), gx = Buffer<float>::from_host(*gpu, {int64_t(x.size())}, x);
    auto gy = Buffer<float>::from_host(*gpu, {int64_t(want.size())}, std::vector<float>(want.size(), 5.f));
    ASSERT_TRUE(row_major_gemv(*gpu, s.m, s.n, s.k, -0.7f, ga.data(), gx.data(), s.ldx, gy.data(), s.ldy)) << name;
    EXPECT_LT(relative_l2(gy.download(), want), 1e-6) << name << " (the spare entries of y kept)";
  }
  Buffer<float> ga(*gpu, {60}), gx(*gpu, {60}), gy(*gpu, {60});
  EXPECT_FALSE(row_major_gemv(*gpu, 3, kRowMajorGemvMaxColumns + 1, 4, 1.f, ga.data(), gx.data(), 4, gy.data(), 3));
}

}  // namespace
}  // namespace strehl
