// The row-major products of kernels/row_major_gemv.h (gemm_row_major's few columns on the GPU; the command matrix's
// long rows, fp32 and bf16): against the CPU's GEMM on the loop's shapes and ragged ones, in each vector width, and
// the cases they leave to the GEMM.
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
std::string name_of(const Shape& s) {
  return std::to_string(s.m) + " x " + std::to_string(s.k) + ", " + std::to_string(s.n) + " columns";
}

// row_major_gemv on the GPU against the CPU's GEMM, random a and x (seeds seed and seed + 1), spare entries of y kept.
void expect_the_cpu_gemm(const Context& gpu, const Shape& s, unsigned seed, double tolerance) {
  auto cpu = testing::cpu_context();
  const auto a = nn::testing::random_values(int64_t(s.m) * s.k, seed);
  const auto x = nn::testing::random_values(int64_t(s.ldx) * s.n, seed + 1);
  std::vector<float> want(size_t(s.ldy) * s.n, 5.f);
  gemm(*cpu, Transpose::yes, Transpose::no, s.m, s.n, s.k, -0.7f, a.data(), s.k, x.data(), s.ldx, 0.f, want.data(), s.ldy);
  auto ga = Buffer<float>::from_host(gpu, {int64_t(a.size())}, a), gx = Buffer<float>::from_host(gpu, {int64_t(x.size())}, x);
  auto gy = Buffer<float>::from_host(gpu, {int64_t(want.size())}, std::vector<float>(want.size(), 5.f));
  ASSERT_TRUE(row_major_gemv(gpu, s.m, s.n, s.k, -0.7f, ga.data(), gx.data(), s.ldx, gy.data(), s.ldy)) << name_of(s);
  EXPECT_LT(relative_l2(gy.download(), want), tolerance) << name_of(s) << " (the spare entries of y kept)";
}

// The loop's action map (float4 rows) and modal filter (1258: float2 rows), an odd k (floats), a ragged row count
// (beyond the block's 8) with spare rows in x and y (float2: ldx even), four columns, and one row.
TEST(RowMajorGemvGpu, EqualsTheCpuGemm) {
  STREHL_GPU_OR_SKIP(gpu);
  if (!env_switch(kRowMajorGemv)) GTEST_SKIP() << "STREHL_ROW_MAJOR_GEMV=0: the products are cuBLAS's";
  for (const Shape& s : {Shape{1258, 1, 1256, 1256, 1258}, Shape{1258, 1, 1258, 1258, 1258}, Shape{37, 2, 1027, 1027, 37},
                         Shape{29, 3, 1030, 1032, 31}, Shape{300, 4, 4100, 4100, 300}, Shape{1, 1, 5, 5, 1}})
    expect_the_cpu_gemm(*gpu, s, 3, 1e-6);
  Buffer<float> ga(*gpu, {60}), gx(*gpu, {60}), gy(*gpu, {60});
  EXPECT_FALSE(row_major_gemv(*gpu, 3, kRowMajorGemvMaxColumns + 1, 4, 1.f, ga.data(), gx.data(), 4, gy.data(), 3));
}

// Long rows (kLongRowGemvLength values or more: the long-row kernel where STREHL_LONG_ROW_GEMV is on, else the warp a
// row): the paper's command matrix shape (1258 x 10304), a ragged row count beyond the block's 4 with 2 and 4 columns,
// and an odd k (floats).
TEST(RowMajorGemvGpu, LongRowsEqualTheCpuGemm) {
  STREHL_GPU_OR_SKIP(gpu);
  if (!env_switch(kRowMajorGemv)) GTEST_SKIP() << "STREHL_ROW_MAJOR_GEMV=0: the products are cuBLAS's";
  for (const Shape& s : {Shape{1258, 1, 10304, 10304, 1258}, Shape{7, 2, 4100, 4104, 9}, Shape{6, 4, 8192, 8192, 6},
                         Shape{5, 3, 4097, 4097, 5}})
    // fp32 rounding grows as sqrt(k): the warp a row and the long-row kernel both differ from Eigen's sums by 1.0e-6 at
    // k = 10304 (H200, fiftieth session)
    expect_the_cpu_gemm(*gpu, s, 8, 3e-6);
}

// A bfloat16 matrix: the CPU's GEMM on its values as floats, float4 rows and odd ones, 1 to 6 columns (two launches
// past 4); each column's bits the same as alone. The CPU leaves it to the caller.
TEST(RowMajorGemvGpu, Bf16MatrixEqualsTheCpuGemmOfItsValues) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  std::vector<bfloat16_bits> none(4);
  std::vector<float> one(4, 1.f), out(1, 0.f);
  EXPECT_FALSE(row_major_gemv(*cpu, 1, 1, 4, 1.f, none.data(), one.data(), 4, out.data(), 1));
  for (const Shape& s : {Shape{1258, 1, 10304, 10304, 1258}, Shape{13, 6, 4100, 4100, 13}, Shape{9, 5, 1001, 1003, 11}}) {
    const std::string name = name_of(s);
    const auto values = nn::testing::random_values(int64_t(s.m) * s.k, 10);
    std::vector<bfloat16_bits> bits(values.size());
    std::vector<float> rounded(values.size());
    for (size_t i = 0; i < values.size(); ++i) rounded[i] = from_bfloat16(bits[i] = to_bfloat16(values[i]));
    const auto x = nn::testing::random_values(int64_t(s.ldx) * s.n, 11);
    std::vector<float> want(size_t(s.ldy) * s.n, 5.f);
    gemm(*cpu, Transpose::yes, Transpose::no, s.m, s.n, s.k, -0.7f, rounded.data(), s.k, x.data(), s.ldx, 0.f,
         want.data(), s.ldy);
    auto ga = Buffer<bfloat16_bits>::from_host(*gpu, {int64_t(bits.size())}, bits);
    auto gx = Buffer<float>::from_host(*gpu, {int64_t(x.size())}, x);
    auto gy = Buffer<float>::from_host(*gpu, {int64_t(want.size())}, std::vector<float>(want.size(), 5.f));
    ASSERT_TRUE(row_major_gemv(*gpu, s.m, s.n, s.k, -0.7f, ga.data(), gx.data(), s.ldx, gy.data(), s.ldy)) << name;
    const auto got = gy.download();
    EXPECT_LT(relative_l2(got, want), 3e-6) << name << " (the spare entries of y kept)";
    auto alone = Buffer<float>::zeros(*gpu, {s.ldy});
    ASSERT_TRUE(row_major_gemv(*gpu, s.m, 1, s.k, -0.7f, ga.data(), gx.data() + int64_t(s.n - 1) * s.ldx, s.ldx,
                               alone.data(), s.ldy));
    const auto last = alone.download();
    for (int i = 0; i < s.m; ++i) ASSERT_EQ(last[i], got[size_t(s.n - 1) * s.ldy + i]) << name << ", row " << i;
  }
}

// A narrow grid (max_blocks below the row groups: STREHL_LINEAR_BLOCKS, each block taking its groups in turn) gives the
// whole grid's bits, fp32 and bf16, on the command matrix's shape and a ragged one; both follow the CPU's GEMM.
TEST(RowMajorGemvGpu, NarrowGridGivesTheWholeGridsBits) {
  STREHL_GPU_OR_SKIP(gpu);
  if (!env_switch(kRowMajorGemv)) GTEST_SKIP() << "STREHL_ROW_MAJOR_GEMV=0: the products are cuBLAS's";
  auto cpu = testing::cpu_context();
  constexpr int kWholeGrid = 1 << 20;  // more blocks than row groups: one group a block
  for (const Shape& s : {Shape{1258, 1, 10304, 10304, 1258}, Shape{29, 2, 4100, 4104, 31}})
    for (const int blocks : {1, 3, 8}) {
      const std::string name = name_of(s) + ", " + std::to_string(blocks) + " blocks";
      const auto a = nn::testing::random_values(int64_t(s.m) * s.k, 21);
      const auto x = nn::testing::random_values(int64_t(s.ldx) * s.n, 22);
      std::vector<bfloat16_bits> bits(a.size());
      for (size_t i = 0; i < a.size(); ++i) bits[i] = to_bfloat16(a[i]);
      std::vector<float> want(size_t(s.ldy) * s.n, 5.f);
      gemm(*cpu, Transpose::yes, Transpose::no, s.m, s.n, s.k, -0.7f, a.data(), s.k, x.data(), s.ldx, 0.f, want.data(),
           s.ldy);
      auto ga = Buffer<float>::from_host(*gpu, {int64_t(a.size())}, a);
      auto gb = Buffer<bfloat16_bits>::from_host(*gpu, {int64_t(bits.size())}, bits);
      auto gx = Buffer<float>::from_host(*gpu, {int64_t(x.size())}, x);
      auto run = [&](bool bf16, int max_blocks) {
        auto gy = Buffer<float>::from_host(*gpu, {int64_t(want.size())}, std::vector<float>(want.size(), 5.f));
        const bool ran = bf16 ? row_major_gemv(*gpu, s.m, s.n, s.k, -0.7f, gb.data(), gx.data(), s.ldx, gy.data(), s.ldy,
                                               max_blocks)
                              : row_major_gemv(*gpu, s.m, s.n, s.k, -0.7f, ga.data(), gx.data(), s.ldx, gy.data(), s.ldy,
                                               max_blocks);
        EXPECT_TRUE(ran) << name;
        return gy.download();
      };
      const auto narrow = run(false, blocks), whole = run(false, kWholeGrid);
      EXPECT_EQ(narrow, whole) << name << ", fp32";
      EXPECT_LT(relative_l2(narrow, want), 3e-6) << name << ", fp32 (the spare entries of y kept)";
      const auto narrow_bf16 = run(true, blocks), whole_bf16 = run(true, kWholeGrid);
      EXPECT_EQ(narrow_bf16, whole_bf16) << name << ", bf16";
      EXPECT_LT(relative_l2(narrow_bf16, want), 1e-2) << name << ", bf16 (the matrix rounded)";
    }
}

}  // namespace
}  // namespace strehl
