// The measured cuBLASLt products (engine/core/tuned_gemm.h, STREHL_TUNED_GEMM) against cuBLAS's own calls
// on the shapes of the batch-1 networks and the loop: the same product within rounding, the same bits at
// every call of a kept algorithm, in a CUDA graph's replays and on another context. The CPU never tunes.
#include <random>

#include "engine/core/cuda_graph.h"
#include "engine/core/env_switch.h"
#include "engine/core/gemm.h"
#include "engine/core/tuned_gemm.h"
#include "kernels/bfloat16.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

// Sets the switch for one test and puts the process's setting back after it.
struct TunedGemmOn {
  TunedGemmOn() { set_tuned_gemm_enabled(true); }
  ~TunedGemmOn() { set_tuned_gemm_enabled(env_switch(kTunedGemm)); }
};

std::vector<float> random_values(size_t count, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal(0.f, 1.f);
  std::vector<float> v(count);
  for (float& x : v) x = normal(rng);
  return v;
}

TEST(TunedGemm, TheCpuNeverTunes) {
  TunedGemmOn on;
  auto cpu = testing::cpu_context();
  const std::vector<float> a = random_values(6, 1), b = random_values(6, 2);
  std::vector<float> c(4, 0.f);
  bool called = false;
  EXPECT_FALSE(tuned_gemm(*cpu, GemmMath::fp32, Transpose::no, Transpose::no, 2, 2, 3, 1.f, a.data(), 2, b.data(), 3,
                          0.f, c.data(), 2, GemmBatch{}, [&](float*) { called = true; }));
  EXPECT_FALSE(called);
  // gemm() on the CPU is Eigen's product, switch or not: c = a (2 x 3) b (3 x 2), column-major.
  gemm(*cpu, Transpose::no, Transpose::no, 2, 2, 3, 1.f, a.data(), 2, b.data(), 3, 0.f, c.data(), 2);
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 2; ++j) {
      float sum = 0.f;
      for (int l = 0; l < 3; ++l) sum += a[size_t(l * 2 + i)] * b[size_t(j * 3 + l)];
      EXPECT_NEAR(c[size_t(j * 2 + i)], sum, 1e-5f);
    }
}

struct ProductShape {
  Transpose trans_a, trans_b;
  int m, n, k;
  const char* what;
};

// The products that matter at batch 1, and one of a training batch.
const ProductShape kShapes[] = {
    {Transpose::no, Transpose::no, 512, 4, 8192, "deepest U-Net convolution (4x4 taps x 512 channels, 2 x 2 pixels)"},
    {Transpose::yes, Transpose::no, 8192, 1, 512, "innermost transposed convolution's taps against 1 pixel"},
    {Transpose::no, Transpose::no, 64, 1600, 576, "SAC policy trunk layer at batch 1 (im2col)"},
    {Transpose::yes, Transpose::no, 1258, 1, 1256, "the loop's row-major constant matrix against one env"},
    {Transpose::no, Transpose::yes, 256, 64, 2048, "a training-batch product, B transposed"},
};

// C = op(A) op(B) + beta C0 by gemm / gemm_tf32 / gemm_bf16 on the GPU (whichever path the switch picks).
std::vector<float> product(const Context& gpu, GemmMath math, const ProductShape& s, float beta, bool through_graph = false) {
  const int a_rows = s.trans_a == Transpose::yes ? s.k : s.m, a_cols = s.trans_a == Transpose::yes ? s.m : s.k;
  const int b_rows = s.trans_b == Transpose::yes ? s.n : s.k, b_cols = s.trans_b == Transpose::yes ? s.k : s.n;
  std::vector<float> a = random_values(size_t(a_rows) * a_cols, 11), b = random_values(size_t(b_rows) * b_cols, 12);
  const std::vector<float> c0 = random_values(size_t(s.m) * s.n, 13);
  auto d_c = Buffer<float>::from_host(gpu, {s.n, s.m}, c0);
  std::vector<bfloat16_bits> a16(a.size()), b16(b.size());
  for (size_t i = 0; i < a.size(); ++i) a16[i] = to_bfloat16(a[i]);
  for (size_t i = 0; i < b.size(); ++i) b16[i] = to_bfloat16(b[i]);
  auto d_a = Buffer<float>::from_host(gpu, {int64_t(a.size())}, a), d_b = Buffer<float>::from_host(gpu, {int64_t(b.size())}, b);
  auto d_a16 = Buffer<bfloat16_bits>::from_host(gpu, {int64_t(a.size())}, a16);
  auto d_b16 = Buffer<bfloat16_bits>::from_host(gpu, {int64_t(b.size())}, b16);
  auto run = [&] {
    if (math == GemmMath::bf16)
      gemm_bf16(gpu, s.trans_a, s.trans_b, s.m, s.n, s.k, 1.f, d_a16.data(), a_rows, d_b16.data(), b_rows, beta, d_c.data(), s.m);
    else
      gemm_in_math(gpu, math == GemmMath::tf32, s.trans_a, s.trans_b, s.m, s.n, s.k, 1.f, d_a.data(), a_rows, d_b.data(),
                   b_rows, beta, d_c.data(), s.m);
  };
  if (!through_graph) {
    run();
    return d_c.download();
  }
  // Three runs through a graph: the warm-up runs directly, the second is captured, the third replayed;
  // C starts from C0 before each, so each gives the one product.
  CudaGraph graph(gpu);
  std::vector<float> out;
  for (int i = 0; i < 3; ++i) {
    d_c.upload(c0);
    graph.run({}, run);
    out = d_c.download();
  }
  return out;
}

TEST(TunedGemmGpu, KeptAlgorithmsGiveTheCublasProductAndTheSameBitsEveryCall) {
  STREHL_GPU_OR_SKIP(gpu);
  auto other = testing::gpu_context_or_skip();  // another stream: it runs each shape by the same kept algorithm
  int products = 0;
  for (GemmMath math : {GemmMath::fp32, GemmMath::tf32, GemmMath::bf16})
    for (const ProductShape& s : kShapes)
      for (float beta : {0.f, 1.f}) {
        SCOPED_TRACE(std::string(s.what) + (math == GemmMath::fp32 ? ", fp32" : math == GemmMath::tf32 ? ", tf32" : ", bf16") +
                     (beta == 0.f ? "" : ", beta 1"));
        set_tuned_gemm_enabled(false);
        const std::vector<float> reference = product(*gpu, math, s, beta);
        TunedGemmOn on;
        const std::vector<float> first = product(*gpu, math, s, beta);  // tunes this shape
        const std::vector<float> again = product(*gpu, math, s, beta);  // by the kept algorithm
        const std::vector<float> replayed = product(*gpu, math, s, beta, true);
        const std::vector<float> elsewhere = product(*other, math, s, beta);
        ++products;
        // fp32 and bf16 (products exact in fp32): both sides sum in fp32 in different orders. TF32: cuBLAS may
        // run a shape on an fp32 SIMT kernel (it did for 64 x 1600 x 576 on an H200), so one side's operands are
        // rounded to TF32 (unit roundoff 2^-11 = 4.9e-4; 3e-4 measured) and the other's are not. A wrong layout
        // or transpose would be off by O(1).
        const double tolerance = math == GemmMath::tf32 ? 2e-3 : 1e-5;
        EXPECT_LT(testing::relative_l2(first, reference), tolerance);
        EXPECT_EQ(again, first);
        EXPECT_EQ(replayed, first);
        EXPECT_EQ(elsewhere, first);
      }
  // One line per shape tuned (at least the products above; other tests may have tuned more).
  EXPECT_GE(int(tuned_gemm_log().size()), products) << "the tuning log";
  for (const std::string& line : tuned_gemm_log()) std::printf("  %s\n", line.c_str());
}

struct BatchedShape {
  Transpose trans_a, trans_b;
  int m, n, k, lda, ldb, ldc;
  int64_t stride_a, stride_b, stride_c;
  const char* what;
};

// The SAC heads' tap convolutions in strict fp32 at a batch of 32 (nn/tap_convolution.cu): 40 x 40 pixels, 9
// taps, 64 channels.
const BatchedShape kBatchedShapes[] = {
    {Transpose::no, Transpose::yes, 1600, 9, 64, 1600, 9, 1600, 64 * 1600, 0, 9 * 1600,
     "tap forward: each sample's pixels x channels against the one shared weight matrix (stride 0)"},
    {Transpose::yes, Transpose::no, 9, 64, 1600, 1600, 1600, 9, 9 * 1600, 64 * 1600, 9 * 64,
     "tap weight gradient: each sample's shifted gradients against its input"},
};

std::vector<float> batched_product(const Context& gpu, const BatchedShape& s, int batch, bool through_graph = false) {
  auto extent = [&](int rows_or_ld, int cols, int64_t stride) { return size_t(stride) * (batch - 1) + size_t(rows_or_ld) * cols; };
  const int a_cols = s.trans_a == Transpose::yes ? s.m : s.k, b_cols = s.trans_b == Transpose::yes ? s.k : s.n;
  auto d_a = Buffer<float>::from_host(gpu, {int64_t(extent(s.lda, a_cols, s.stride_a))},
                                      random_values(extent(s.lda, a_cols, s.stride_a), 21));
  auto d_b = Buffer<float>::from_host(gpu, {int64_t(extent(s.ldb, b_cols, s.stride_b))},
                                      random_values(extent(s.ldb, b_cols, s.stride_b), 22));
  Buffer<float> d_c(gpu, {int64_t(extent(s.ldc, s.n, s.stride_c))});
  auto run = [&] {
    gemm_batched(gpu, s.trans_a, s.trans_b, s.m, s.n, s.k, 1.f, d_a.data(), s.lda, s.stride_a, d_b.data(), s.ldb,
                 s.stride_b, 0.f, d_c.data(), s.ldc, s.stride_c, batch);
  };
  CudaGraph graph(gpu);
  for (int i = 0; i < (through_graph ? 3 : 1); ++i) graph.run({}, run);
  return d_c.download();
}

TEST(TunedGemmGpu, BatchedProductsWithAndWithoutASharedMatrix) {
  STREHL_GPU_OR_SKIP(gpu);
  for (const BatchedShape& s : kBatchedShapes) {
    SCOPED_TRACE(s.what);
    set_tuned_gemm_enabled(false);
    const std::vector<float> reference = batched_product(*gpu, s, 32);
    TunedGemmOn on;
    const std::vector<float> first = batched_product(*gpu, s, 32);
    EXPECT_LT(testing::relative_l2(first, reference), 1e-5);
    EXPECT_EQ(batched_product(*gpu, s, 32), first);
    EXPECT_EQ(batched_product(*gpu, s, 32, true), first);
  }
  for (const std::string& line : tuned_gemm_log())
    if (line.find("batched") != std::string::npos) std::printf("  %s\n", line.c_str());
}

}  // namespace
}  // namespace strehl
