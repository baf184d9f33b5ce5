// Core: buffers, for_each on both drivers, reductions, RNG streams, FFT and GEMM wrappers.
#include <cstdlib>
#include <numeric>

#include "engine/core/buffer.h"
#include "engine/core/cuda_graph.h"
#include "engine/core/env_switch.h"
#include "engine/core/fft.h"
#include "engine/core/gemm.h"
#include "kernels/fast_divmod.h"
#include "kernels/random.h"
#include "kernels/reduce.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

std::vector<float> normal_samples(const Context& ctx, int64_t n, uint32_t seed) {
  Buffer<float> out(ctx, {n});
  float* p = out.data();
  for_each(ctx, n, [=] STREHL_HD(int64_t i) { p[i] = float(standard_normal({seed, 99u}, i)); });
  return out.download();
}

// Poisson draws with mean(i) = base + (i % 50) * step. (Device lambdas must live in free functions.)
std::vector<float> poisson_samples(const Context& ctx, int64_t n, double base, double step) {
  Buffer<float> out(ctx, {n});
  float* p = out.data();
  for_each(ctx, n, [=] STREHL_HD(int64_t i) { p[i] = float(poisson_sample({5u, 2u}, i, base + (i % 50) * step)); });
  return out.download();
}

// Quotients and remainders of n[i] by d[i] through FastDivmod on the context's driver.
std::vector<int> fast_divmods(const Context& ctx, const std::vector<int>& n, const std::vector<int>& d) {
  auto nb = Buffer<int>::from_host(ctx, {int64_t(n.size())}, n), db = Buffer<int>::from_host(ctx, {int64_t(d.size())}, d);
  Buffer<int> out(ctx, {2 * int64_t(n.size())});
  const int *np = nb.data(), *dp = db.data();
  int* op = out.data();
  for_each(ctx, int64_t(n.size()), [=] STREHL_HD(int64_t i) { FastDivmod(dp[i]).divmod(np[i], op[2 * i], op[2 * i + 1]); });
  return out.download();
}

// Divisors 1-2048, powers of two and their neighbours up to 2^31 - 1, and primes; for each, the numerators
// where a rounding error would show first (0, multiples of d and their neighbours, 2^31 - 1) and random ones.
void divmod_cases(std::vector<int>& n, std::vector<int>& d) {
  std::vector<int> divisors;
  for (int v = 1; v <= 2048; ++v) divisors.push_back(v);
  for (int k = 11; k <= 31; ++k)
    for (int64_t v : {(int64_t(1) << k) - 1, int64_t(1) << k, (int64_t(1) << k) + 1})
      if (v < (int64_t(1) << 31)) divisors.push_back(int(v));
  for (int v : {4099, 65521, 1000003, 2147483629}) divisors.push_back(v);
  uint64_t state = 12345;
  auto next = [&] { return int((state = state * 6364136223846793005ull + 1442695040888963407ull) >> 33); };
  const int64_t top = (int64_t(1) << 31) - 1;
  for (int v : divisors) {
    const int64_t m = top / v * v;
    for (int64_t x : {int64_t(0), int64_t(1), int64_t(v) - 1, int64_t(v), int64_t(v) + 1, m - 1, m, top})
      if (x >= 0 && x <= top) n.push_back(int(x)), d.push_back(v);
    for (int r = 0; r < 24; ++r) n.push_back(next()), d.push_back(v);
  }
}

void expect_exact_divmods(const std::vector<int>& got, const std::vector<int>& n, const std::vector<int>& d) {
  int64_t wrong = 0;
  for (size_t i = 0; i < n.size(); ++i)
    if (got[2 * i] != n[i] / d[i] || got[2 * i + 1] != n[i] % d[i]) {
      if (++wrong <= 5) ADD_FAILURE() << n[i] << " / " << d[i] << ": " << got[2 * i] << " r " << got[2 * i + 1];
    }
  EXPECT_EQ(wrong, 0) << "of " << n.size() << " divisions";
}

TEST(Core, BufferRoundTripAndMove) {
  auto ctx = testing::cpu_context();
  std::vector<float> host(100);
  std::iota(host.begin(), host.end(), 0.f);
  auto b = Buffer<float>::from_host(*ctx, {10, 10}, host);
  Buffer<float> moved = std::move(b);
  EXPECT_TRUE(b.empty());
  EXPECT_EQ(b.size(), 0) << "a moved-from buffer holds nothing";
  EXPECT_EQ(Buffer<unsigned>().size(), 0) << "a default buffer is no one-element buffer (the implicit convolution "
                                             "allocated its arrivals on size() != 1 and launched with a null pointer)";
  EXPECT_EQ(Buffer<unsigned>::zeros(*ctx, {1}).size(), 1);
  EXPECT_EQ(moved.download(), host);
  EXPECT_THROW(moved.upload(std::vector<float>(3)), Error);
}

TEST(Core, NormalStreamMomentsAndDeterminism) {
  auto ctx = testing::cpu_context();
  auto a = normal_samples(*ctx, 200000, 7);
  auto b = normal_samples(*ctx, 200000, 7);
  auto c = normal_samples(*ctx, 200000, 8);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  double m = 0, v = 0;
  for (float x : a) m += x;
  m /= a.size();
  for (float x : a) v += (x - m) * (x - m);
  v /= a.size();
  EXPECT_NEAR(m, 0.0, 0.01);
  EXPECT_NEAR(v, 1.0, 0.01);
}

TEST(Core, PoissonMeanAndVariance) {
  auto ctx = testing::cpu_context();
  for (double mean : {0.5, 3.0, 11.9, 12.5, 200.0, 5e4}) {
    const int64_t n = 200000;
    auto h = poisson_samples(*ctx, n, mean, 0.0);
    double m = 0, v = 0;
    for (float x : h) m += x;
    m /= n;
    for (float x : h) v += (x - m) * (x - m);
    v /= n;
    EXPECT_NEAR(m / mean, 1.0, 5 * std::sqrt(1.0 / (mean * n)) + 1e-4) << "mean " << mean;
    EXPECT_NEAR(v / mean, 1.0, 0.02) << "mean " << mean;
  }
}

TEST(Core, SegmentedReductions) {
  auto ctx = testing::cpu_context();
  std::vector<float> host(3 * 1000);
  for (size_t i = 0; i < host.size(); ++i) host[i] = float((i * 37) % 101) - 50.f;
  auto in = Buffer<float>::from_host(*ctx, {3, 1000}, host);
  Buffer<float> sum(*ctx, {3}), mx(*ctx, {3});
  segmented_sum(*ctx, in.data(), 3, 1000, sum.data());
  segmented_max(*ctx, in.data(), 3, 1000, mx.data());
  for (int s = 0; s < 3; ++s) {
    double ref = 0;
    float refmax = -1e30f;
    for (int i = 0; i < 1000; ++i) {
      ref += host[s * 1000 + i];
      refmax = std::max(refmax, host[s * 1000 + i]);
    }
    EXPECT_FLOAT_EQ(sum.download()[s], float(ref));
    EXPECT_EQ(mx.download()[s], refmax);
  }
}

TEST(Core, FftOfDeltaIsFlatAndRoundTrips) {
  auto ctx = testing::cpu_context();
  const int n = 64;
  std::vector<cfloat> host(2 * n * n, cfloat{0, 0});
  host[0] = {1, 0};
  host[n * n + 5] = {2, 0};
  auto b = Buffer<cfloat>::from_host(*ctx, {2, n, n}, host);
  Fft2d fft(*ctx, 2, n, n);
  fft.forward(b.data());
  auto f = b.download();
  EXPECT_NEAR(f[17].re, 1.0, 1e-6);
  EXPECT_NEAR(std::hypot(f[n * n + 17].re, f[n * n + 17].im), 2.0, 1e-5);
  fft.inverse(b.data());
  auto back = b.download();
  EXPECT_NEAR(back[n * n + 5].re / (n * n), 2.0, 1e-5);
}

TEST(Core, FastDivmodEqualsIntegerDivision) {
  std::vector<int> n, d;
  divmod_cases(n, d);
  expect_exact_divmods(fast_divmods(*testing::cpu_context(), n, d), n, d);
}

TEST(Core, GemmMatchesNaiveProduct) {
  auto ctx = testing::cpu_context();
  const int m = 5, n = 3, k = 4;
  std::vector<float> a(m * k), b(k * n), c(m * n, 1.f);
  for (int i = 0; i < m * k; ++i) a[i] = float(i % 7) - 3;
  for (int i = 0; i < k * n; ++i) b[i] = float(i % 5) - 2;
  gemm(*ctx, Transpose::no, Transpose::no, m, n, k, 2.f, a.data(), m, b.data(), k, 1.f, c.data(), m);
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < n; ++j) {
      float ref = 1.f;
      for (int l = 0; l < k; ++l) ref += 2.f * a[i + l * m] * b[l + j * k];
      EXPECT_FLOAT_EQ(c[i + j * m], ref);
    }
  std::vector<float> c_tf32(m * n, 1.f);  // the CPU has no TF32: gemm_tf32 is gemm there, to the bit
  gemm_tf32(*ctx, Transpose::no, Transpose::no, m, n, k, 2.f, a.data(), m, b.data(), k, 1.f, c_tf32.data(), m);
  EXPECT_EQ(c_tf32, c);
}

// A graph's key: equal only for the same values in the same order and number.
TEST(Core, GraphKeysCompareEveryValue) {
  float a = 0, b = 0;
  EXPECT_EQ(GraphKey(&a, &b, int64_t(256)), GraphKey(&a, &b, int64_t(256)));
  EXPECT_NE(GraphKey(&a, &b, int64_t(256)), GraphKey(&a, &b, int64_t(128)));
  EXPECT_NE(GraphKey(&a, &b), GraphKey(&b, &a));
  EXPECT_NE(GraphKey(&a, &b), GraphKey(&a, &b, nullptr));  // a trailing null still counts
  EXPECT_EQ(GraphKey(), GraphKey());
  const GraphKey k{&a, int64_t(3)};
  GraphKey copy = k, mutable_key{&b};
  GraphKey copy_of_mutable = mutable_key;  // the copy constructor, not the values constructor
  EXPECT_EQ(copy, k);
  EXPECT_EQ(copy_of_mutable, GraphKey(&b));
}

// ---- CPU vs GPU parity ----

// The benchmark switches: "1" and "0" override the default, anything else (or unset) keeps it.
TEST(Core, EnvSwitchesOverrideTheirDefaults) {
  const EnvSwitch on_by_default{"STREHL_TEST_SWITCH", true}, off_by_default{"STREHL_TEST_SWITCH", false};
  unsetenv("STREHL_TEST_SWITCH");
  EXPECT_TRUE(env_switch(on_by_default));
  EXPECT_FALSE(env_switch(off_by_default));
  setenv("STREHL_TEST_SWITCH", "0", 1);
  EXPECT_FALSE(env_switch(on_by_default));
  setenv("STREHL_TEST_SWITCH", "1", 1);
  EXPECT_TRUE(env_switch(off_by_default));
  setenv("STREHL_TEST_SWITCH", "yes", 1);
  EXPECT_FALSE(env_switch(off_by_default));
  unsetenv("STREHL_TEST_SWITCH");
  const char* old = std::getenv(kTapKernels.variable);
  const std::string saved = old ? old : "";
  setenv(kTapKernels.variable, "1", 1);
  EXPECT_NE(describe_env_switches().find("STREHL_TAP_KERNELS=1"), std::string::npos) << describe_env_switches();
  setenv(kTapKernels.variable, "0", 1);
  EXPECT_NE(describe_env_switches().find("STREHL_TAP_KERNELS=0"), std::string::npos) << describe_env_switches();
  if (old)
    setenv(kTapKernels.variable, saved.c_str(), 1);
  else
    unsetenv(kTapKernels.variable);
}

// The benchmark counts: a whole number in range overrides the default; anything else is refused by name.
TEST(Core, EnvCountsTakeWholeNumbersInRange) {
  const EnvCount count{"STREHL_TEST_COUNT", 3, 100};
  unsetenv("STREHL_TEST_COUNT");
  EXPECT_EQ(env_count(count), 3);
  setenv("STREHL_TEST_COUNT", "16", 1);
  EXPECT_EQ(env_count(count), 16);
  setenv("STREHL_TEST_COUNT", "0", 1);
  EXPECT_EQ(env_count(count), 0);
  for (const char* bad : {"-1", "101", "8x", "eight"}) {
    setenv("STREHL_TEST_COUNT", bad, 1);
    try {
      env_count(count);
      ADD_FAILURE() << "accepted '" << bad << "'";
    } catch (const std::exception& e) {
      EXPECT_NE(std::string(e.what()).find("STREHL_TEST_COUNT='" + std::string(bad) + "'"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("from 0 to 100"), std::string::npos) << e.what();
    }
  }
  unsetenv("STREHL_TEST_COUNT");
  EXPECT_NE(describe_env_switches().find("STREHL_LINEAR_BLOCKS="), std::string::npos) << describe_env_switches();
}

TEST(CoreParity, NormalAndPoissonStreams) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  auto a = normal_samples(*cpu, 100000, 3), b = normal_samples(*gpu, 100000, 3);
  EXPECT_LT(testing::relative_l2(b, a), testing::kParityFp32);
  const int64_t n = 100000;
  auto pc = poisson_samples(*cpu, n, 0.3, 4.0), pg = poisson_samples(*gpu, n, 0.3, 4.0);
  int64_t differ = 0;
  for (int64_t i = 0; i < n; ++i) differ += pc[i] != pg[i];
  EXPECT_LE(differ, n / 10000) << "Poisson draws differing between CPU and GPU";
}

TEST(CoreParity, FastDivmodOnTheGpuEqualsIntegerDivision) {
  STREHL_GPU_OR_SKIP(gpu);
  std::vector<int> n, d;
  divmod_cases(n, d);
  expect_exact_divmods(fast_divmods(*gpu, n, d), n, d);
}

TEST(CoreParity, FftReductionGemm) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  const int n = 256, batch = 3;
  std::vector<cfloat> host(batch * n * n);
  for (size_t i = 0; i < host.size(); ++i) host[i] = {float(std::sin(0.01 * i)), float(std::cos(0.013 * i * i))};
  auto run_fft = [&](const Context& ctx) {
    auto b = Buffer<cfloat>::from_host(ctx, {batch, n, n}, host);
    Fft2d fft(ctx, batch, n, n);
    fft.forward(b.data());
    auto out = b.download();
    return std::vector<float>(reinterpret_cast<float*>(out.data()), reinterpret_cast<float*>(out.data()) + 2 * out.size());
  };
  EXPECT_LT(testing::relative_l2(run_fft(*gpu), run_fft(*cpu)), testing::kParityFft);

  std::vector<float> data(4 * 5000);
  for (size_t i = 0; i < data.size(); ++i) data[i] = float(std::sin(0.37 * i));
  auto run_reduce = [&](const Context& ctx) {
    auto in = Buffer<float>::from_host(ctx, {4, 5000}, data);
    Buffer<float> out(ctx, {8});
    segmented_sum(ctx, in.data(), 4, 5000, out.data());
    segmented_max(ctx, in.data(), 4, 5000, out.data() + 4);
    return out.download();
  };
  EXPECT_LT(testing::relative_l2(run_reduce(*gpu), run_reduce(*cpu)), testing::kParityReduction);

  // Long segments (the science camera's PSF planes) are cut into chunks on the GPU: the maxima stay
  // exact, wherever the largest value sits (a segment's first or last value, or inside it).
  for (const auto& case_shape : {std::pair<int, int64_t>{1, (1 << 20) + 3}, {3, 300001}, {7, 8193}}) {
    const int segments = case_shape.first;  // (named copies: a lambda may not capture structured bindings in C++17)
    const int64_t length = case_shape.second;
    std::vector<float> planes(size_t(segments) * length);
    for (size_t i = 0; i < planes.size(); ++i) planes[i] = float(std::sin(0.001 * i));
    for (int s = 0; s < segments; ++s) planes[size_t(s) * length + (s == 0 ? length - 1 : s == 1 ? 0 : 8192)] = 2.f + s;
    auto run_max = [&](const Context& ctx) {
      auto in = Buffer<float>::from_host(ctx, {segments, length}, planes);
      Buffer<float> out(ctx, {segments});
      segmented_max(ctx, in.data(), segments, length, out.data());
      return out.download();
    };
    EXPECT_EQ(run_max(*gpu), run_max(*cpu)) << segments << " segments of " << length;
  }

  const int m = 70, k = 90, cols = 5;
  std::vector<float> a(m * k), b(k * cols);
  for (size_t i = 0; i < a.size(); ++i) a[i] = float(std::cos(0.1 * i));
  for (size_t i = 0; i < b.size(); ++i) b[i] = float(std::sin(0.2 * i));
  auto run_gemm = [&](const Context& ctx) {
    auto A = Buffer<float>::from_host(ctx, {k, m}, a);
    auto B = Buffer<float>::from_host(ctx, {cols, k}, b);
    Buffer<float> C(ctx, {cols, m});
    gemm(ctx, Transpose::no, Transpose::no, m, cols, k, 1.f, A.data(), m, B.data(), k, 0.f, C.data(), m);
    return C.download();
  };
  EXPECT_LT(testing::relative_l2(run_gemm(*gpu), run_gemm(*cpu)), testing::kParityFp32);
  // TF32 tensor cores round the operands to 10-bit mantissas (relative 2^-11 a product): within 1e-3.
  // (cuBLAS may still pick an fp32 kernel for a shape this small, so no test that TF32 ran.)
  using Product = decltype(&gemm);
  auto transposed = [&](const Context& ctx, Product product) {  // C^T = B^T A^T, both operands transposed
    auto A = Buffer<float>::from_host(ctx, {k, m}, a);
    auto B = Buffer<float>::from_host(ctx, {cols, k}, b);
    Buffer<float> C(ctx, {cols, m});
    product(ctx, Transpose::yes, Transpose::yes, cols, m, k, 1.f, B.data(), k, A.data(), m, 0.f, C.data(), cols);
    return C.download();
  };
  EXPECT_LT(testing::relative_l2(transposed(*gpu, &gemm_tf32), transposed(*cpu, &gemm)), 1e-3);
}

}  // namespace
}  // namespace strehl
