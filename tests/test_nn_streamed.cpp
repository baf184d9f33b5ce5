// The streamed formulation (control.unet_conv: streamed): the transposed convolutions' prepared
// (out k k) x in weight layout gives the same forward as the plain GEMM one on the CPU (fp32 and
// bf16), and on the GPU the weight-streaming kernel equals cuBLAS for every column count it takes
// and the streamed U-Net follows the CPU (GPU cases skip without a GPU). The gathered operands
// (gathered_operand.h) hold im2col's and the concat's values, and the kernel gives the same bits over them; a concat
// reads a transposed convolution's columns, stored or as unsummed split chunks, as the image col2im writes.
#include <array>
#include <type_traits>

#include "engine/core/gemm.h"
#include "nn/concat.h"
#include "nn/gathered_operand.h"
#include "nn/streamed_gemm.h"
#include "tests/nn_cases.h"
#include "tests/test_inputs.h"

namespace strehl::nn {
namespace {

using strehl::testing::relative_l2;

std::vector<float> transposed_forward(const Context& ctx, bool streamed, bool bf16, Dims xd, const std::vector<float>& x) {
  Conv2dConfig config{6, 4, 4, 2, 1, true};
  config.gemm = true;
  config.streamed = streamed;
  config.bf16 = bf16;
  ParameterSlab slab;
  ConvTranspose2d layer(slab, "deconv", config);
  slab.allocate(ctx);
  slab.initialise(5);
  layer.prepare_inference(ctx);
  auto bx = Buffer<float>::from_host(ctx, {xd.count()}, x);
  ConstTensor y = layer.forward(ctx, {bx.data(), xd});
  return strehl::testing::download(ctx, y.data, size_t(y.dims.count()));
}

TEST(nnStreamed, TransposedConvRowsLayoutMatchesTheGemmForward) {
  auto cpu = strehl::testing::cpu_context();
  for (bool bf16 : {false, true})
    for (int n : {1, 2}) {
      const Dims xd{n, 6, 2, 2};
      const auto x = testing::random_values(xd.count(), 3 + n);
      EXPECT_LT(relative_l2(transposed_forward(*cpu, true, bf16, xd, x), transposed_forward(*cpu, false, bf16, xd, x)), 1e-6)
          << (bf16 ? "bf16" : "fp32") << ", batch " << n;
    }
  Conv2dConfig c{4, 4, 3};
  c.streamed = true;  // without gemm
  ParameterSlab slab;
  EXPECT_THROW(Conv2d(slab, "a", c), Error);
  EXPECT_THROW(ConvTranspose2d(slab, "b", c), Error);
}

// The kernel against cuBLAS on the same operands, fp32 and bf16 (cuBLAS widens bf16 to fp32 sums too),
// one after the other on the same arrival counts: a split product that left them nonzero would leave
// the zeroed output as it was for the second.
void expect_kernel_equals_cublas(const Context& gpu, int m, int n, int k) {
  const auto w = testing::random_values(int64_t(m) * k, 1), x = testing::random_values(int64_t(k) * n, 2);
  auto bw = Buffer<float>::from_host(gpu, {int64_t(m) * k}, w), bx = Buffer<float>::from_host(gpu, {int64_t(k) * n}, x);
  Buffer<float> streamed(gpu, {int64_t(m) * n}), reference(gpu, {int64_t(m) * n});
  const size_t partial_bytes = streamed_gemm_workspace_bytes(gpu, m, n, k);
  Buffer<float> partials(gpu, {int64_t(partial_bytes / sizeof(float)) + 1});
  const std::string shape = "m " + std::to_string(m) + ", n " + std::to_string(n) + ", k " + std::to_string(k);
  StreamedGemmCounts counts;
  streamed.fill_zero();
  ASSERT_TRUE(streamed_gemm(gpu, m, n, k, bw.data(), bx.data(), streamed.data(), partials.data(), counts)) << shape;
  gemm(gpu, Transpose::no, Transpose::no, n, m, k, 1.f, bx.data(), n, bw.data(), k, 0.f, reference.data(), n);
  EXPECT_LT(relative_l2(streamed.download(), reference.download()), 1e-5) << "fp32, " << shape;
  Buffer<bfloat16_bits> hw(gpu, {int64_t(m) * k}), hx(gpu, {int64_t(k) * n});
  convert_to_bfloat16(gpu, int64_t(m) * k, bw.data(), hw.data());
  convert_to_bfloat16(gpu, int64_t(k) * n, bx.data(), hx.data());
  streamed.fill_zero();
  ASSERT_TRUE(streamed_gemm(gpu, m, n, k, hw.data(), hx.data(), streamed.data(), partials.data(), counts)) << shape;
  gemm_bf16(gpu, Transpose::no, Transpose::no, n, m, k, 1.f, hx.data(), n, hw.data(), k, 0.f, reference.data(), n);
  EXPECT_LT(relative_l2(streamed.download(), reference.download()), 1e-5) << "bf16, " << shape;
}

TEST(nnStreamedGpu, KernelEqualsCublasForEveryColumnCount) {
  STREHL_GPU_OR_SKIP(gpu);
  // A partial last block of rows, K split into chunks with a shorter last one.
  for (int n : {1, 2, 3, 4, 5, 8, 11, 16}) expect_kernel_equals_cublas(*gpu, 37, n, 1028);
  // The U-Net's deep shapes: 512 rows of 8192 (convolutions), 8192 rows of 512 (transposed); one too small to split.
  for (int n : {1, 4, 16}) expect_kernel_equals_cublas(*gpu, 512, n, 8192);
  expect_kernel_equals_cublas(*gpu, 8192, 1, 512);
  expect_kernel_equals_cublas(*gpu, 5, 3, 8);
  Buffer<float> any(*gpu, {64 * 17});
  StreamedGemmCounts counts;
  EXPECT_FALSE(streamed_gemm(*gpu, 4, 17, 16, any.data(), any.data(), any.data(), any.data(), counts))
      << "more than 16 columns";
  EXPECT_FALSE(streamed_gemm(*gpu, 4, 2, 18, any.data(), any.data(), any.data(), any.data(), counts))
      << "k not a multiple of 4";
}

// An eval BatchNorm over `channels` then `op`, its statistics in buffers of ctx (kept alive by `keep`).
ChannelTransform batch_norm_transform(const Context& ctx, int channels, PointwiseOp op, unsigned seed,
                                      std::vector<Buffer<float>>& keep) {
  keep.push_back(Buffer<float>::from_host(ctx, {channels}, testing::random_values(channels, seed)));
  keep.push_back(Buffer<float>::from_host(ctx, {channels}, testing::random_values(channels, seed + 1, 0.5f, 2.f)));
  keep.push_back(Buffer<float>::from_host(ctx, {channels}, testing::random_values(channels, seed + 2)));
  keep.push_back(Buffer<float>::from_host(ctx, {channels}, testing::random_values(channels, seed + 3)));
  ChannelTransform t;
  const size_t last = keep.size();
  t.mean = keep[last - 4].data(), t.var = keep[last - 3].data(), t.gamma = keep[last - 2].data();
  t.beta = keep[last - 1].data(), t.eps = 1e-5f;
  return t.with_op(op, 0.2f);
}

// The down convolutions' shapes (4x4, stride 2, padding 1) to 4x4, 2x2 and 1x1 outputs, batch 1 and 2, and a 3x3.
const ConvGeometry kGeometries[] = {{1, 32, 8, 8, 4, 4, 2, 1}, {1, 64, 4, 4, 4, 4, 2, 1}, {1, 64, 2, 2, 4, 4, 2, 1},
                                    {2, 8, 4, 4, 4, 4, 2, 1}, {1, 4, 5, 3, 3, 3, 1, 1}};

TEST(nnStreamed, GatheredOperandsHoldTheStoredValues) {
  auto cpu = strehl::testing::cpu_context();
  std::vector<Buffer<float>> keep;
  for (const ConvGeometry& g : kGeometries) {
    const auto image = testing::random_values(int64_t(g.n) * g.c * g.h * g.w, 7);
    const auto bi = Buffer<float>::from_host(*cpu, {int64_t(image.size())}, image);
    const ChannelTransform f = batch_norm_transform(*cpu, g.c, PointwiseOp::leaky_relu, 11, keep);
    Buffer<float> columns(*cpu, {g.rows() * g.columns()});
    im2col(*cpu, g, bi.data(), columns.data(), f);
    const auto stored = columns.download();
    const Im2colOperand gathered(g, bi.data(), f);
    ASSERT_EQ(gathered.rows(), g.rows());
    ASSERT_EQ(gathered.columns(), g.columns());
    int64_t differ = 0;
    for (int r = 0; r < g.rows(); ++r)
      for (int c = 0; c < g.columns(); ++c) differ += gathered(r, c) != stored[r * g.columns() + c];
    EXPECT_EQ(differ, 0) << "im2col of " << g.c << " x " << g.h << " x " << g.w << ", batch " << g.n;
    // a channel's taps at once (the streamed kernel's tap staging): the same values
    auto taps_differ = [&](auto kernel) {
      constexpr int K = decltype(kernel)::value;
      int64_t d = 0;
      for (int ch = 0; ch < g.c; ++ch)
        for (int col = 0; col < g.columns(); ++col) {
          float v[K * K];
          gathered.channel_taps<K, K>(ch, col, v);
          for (int t = 0; t < K * K; ++t) d += v[t] != stored[(int64_t(ch) * K * K + t) * g.columns() + col];
        }
      return d;
    };
    if (g.kh == 4 && g.kw == 4) EXPECT_EQ(taps_differ(std::integral_constant<int, 4>{}), 0) << "4 x 4 taps, " << g.c;
    if (g.kh == 3 && g.kw == 3) EXPECT_EQ(taps_differ(std::integral_constant<int, 3>{}), 0) << "3 x 3 taps, " << g.c;
  }
  for (int cb : {0, 6})
    for (int n : {1, 2}) {
      const int ca = 5, plane = 12;
      const auto a = testing::random_values(int64_t(n) * ca * plane, 3);
      const auto b = testing::random_values(int64_t(n) * 6 * plane, 4);
      const auto ba = Buffer<float>::from_host(*cpu, {int64_t(a.size())}, a);
      const auto bb = Buffer<float>::from_host(*cpu, {int64_t(b.size())}, b);
      const ConcatOperand gathered(n, plane, ba.data(), ca, batch_norm_transform(*cpu, ca, PointwiseOp::relu, 21, keep),
                                   cb ? bb.data() : nullptr, cb, ChannelTransform{}.with_op(PointwiseOp::relu));
      Buffer<float> out(*cpu, {gathered.rows() * gathered.columns()});
      Buffer<bfloat16_bits> out16(*cpu, {gathered.rows() * gathered.columns()});
      concat_transformed_cnhw(*cpu, gathered, out.data());
      concat_transformed_cnhw(*cpu, gathered, out16.data());
      const auto stored = out.download();
      const auto stored16 = out16.download();
      // CNHW: channel-major, then sample, then pixel; the stored values against the inputs by hand
      EXPECT_EQ(stored[(1 * n + 0) * plane + 3], std::max(0.f, gathered.ta(1, a[(0 * ca + 1) * plane + 3])));
      if (cb) EXPECT_EQ(stored[((ca + 2) * n + n - 1) * plane + 7], std::max(0.f, b[((n - 1) * cb + 2) * plane + 7]));
      int64_t differ = 0;
      for (int r = 0; r < gathered.rows(); ++r)
        for (int c = 0; c < gathered.columns(); ++c) {
          const float v = gathered(r, c);
          differ += v != stored[r * gathered.columns() + c] || to_bfloat16(v) != stored16[r * gathered.columns() + c];
        }
      EXPECT_EQ(differ, 0) << "concat of " << ca << " + " << cb << " channels, batch " << n;
    }
}

// The concat whose deeper part is left as a transposed convolution's columns (Col2imImage), stored or as a split
// product's chunk sums (SplitSums), against the concat of the image col2im() writes from them: the same values, fp32
// and bf16, value by value and by the concat kernel.
void expect_concat_of_columns_equals_stored(const Context& ctx) {
  std::vector<Buffer<float>> keep;
  for (const ConvGeometry& g : {ConvGeometry{1, 6, 4, 4, 4, 4, 2, 1}, ConvGeometry{2, 5, 8, 8, 4, 4, 2, 1},
                                ConvGeometry{1, 3, 6, 4, 3, 3, 1, 1}, ConvGeometry{1, 64, 32, 32, 4, 4, 2, 1}}) {
    const int ca = 7, plane = g.h * g.w;
    // The columns as a product split three ways leaves them (SplitSums), and summed in chunk order.
    const int64_t size = g.rows() * g.columns();
    const auto chunks = testing::random_values(3 * size, 13);
    std::vector<float> summed(size);
    for (int64_t i = 0; i < size; ++i) {
      float sum = 0.f;
      for (int c = 0; c < 3; ++c) sum += chunks[c * size + i];
      summed[i] = sum;
    }
    const auto columns = Buffer<float>::from_host(ctx, {size}, summed);
    const auto split = Buffer<float>::from_host(ctx, {3 * size}, chunks);
    const auto a = Buffer<float>::from_host(ctx, {int64_t(g.n) * ca * plane}, testing::random_values(int64_t(g.n) * ca * plane, 14));
    const ChannelTransform f = batch_norm_transform(ctx, g.c, PointwiseOp::identity, 51, keep);
    const ChannelTransform ta = batch_norm_transform(ctx, ca, PointwiseOp::relu, 61, keep);
    const ChannelTransform relu = ChannelTransform{}.with_op(PointwiseOp::relu);
    Buffer<float> image(ctx, {int64_t(g.n) * g.c * plane});
    col2im(ctx, g, columns.data(), image.data(), f);
    const ConcatOperand stored(g.n, plane, a.data(), ca, ta, image.data(), g.c, relu);
    const ConcatOperand read(g.n, plane, a.data(), ca, ta, Col2imImage(g, columns.data(), f), relu);
    const ConcatOperand read_split(g.n, plane, a.data(), ca, ta, Col2imImage(g, SplitSums{split.data(), 3, size}, f), relu);
    ASSERT_EQ(read.rows(), stored.rows());
    ASSERT_EQ(read.columns(), stored.columns());
    const std::string what = std::to_string(g.c) + " x " + std::to_string(g.h) + " x " + std::to_string(g.w) +
                             ", batch " + std::to_string(g.n);
    Buffer<float> out(ctx, {stored.rows() * stored.columns()}), out_read(ctx, {stored.rows() * stored.columns()});
    Buffer<bfloat16_bits> out16(ctx, {stored.rows() * stored.columns()}), out16_read(ctx, {stored.rows() * stored.columns()});
    concat_transformed_cnhw(ctx, stored, out.data());
    concat_transformed_cnhw(ctx, read, out_read.data());
    concat_transformed_cnhw(ctx, stored, out16.data());
    concat_transformed_cnhw(ctx, read, out16_read.data());
    const auto values = out.download();
    EXPECT_EQ(out_read.download(), values) << "fp32, " << what;
    EXPECT_EQ(out16_read.download(), out16.download()) << "bf16, " << what;
    concat_transformed_cnhw(ctx, read_split, out_read.data());
    concat_transformed_cnhw(ctx, read_split, out16_read.data());
    EXPECT_EQ(out_read.download(), values) << "fp32, split three ways, " << what;
    EXPECT_EQ(out16_read.download(), out16.download()) << "bf16, split three ways, " << what;
    int64_t positive = 0;
    for (float v : values) positive += v > 0.f;
    EXPECT_GT(positive, int64_t(values.size()) / 4) << "a non-trivial concat, " << what;
    if (ctx.on_gpu()) continue;
    int64_t differ = 0;
    for (int r = 0; r < stored.rows(); ++r)
      for (int c = 0; c < stored.columns(); ++c) differ += read(r, c) != stored(r, c) || read_split(r, c) != stored(r, c);
    EXPECT_EQ(differ, 0) << what;
  }
}

TEST(nnStreamed, ConcatReadsTheDeeperOutputFromItsColumns) {
  expect_concat_of_columns_equals_stored(*strehl::testing::cpu_context());
}

TEST(nnStreamedGpu, ConcatReadsTheDeeperOutputFromItsColumns) {
  STREHL_GPU_OR_SKIP(gpu);
  expect_concat_of_columns_equals_stored(*gpu);
}

// The kernel over a gathered operand against the kernel over the same operand stored first: the same bits,
// fp32 and bf16 (whose products round each gathered value to bfloat16 as the stored operand is rounded).
template <class Operand, class Store>
void expect_gathered_equals_stored(const Context& gpu, int m, const Operand& x, Store store, const std::string& what) {
  const int n = int(x.columns()), k = int(x.rows());
  const auto w = testing::random_values(int64_t(m) * k, 5);
  auto bw = Buffer<float>::from_host(gpu, {int64_t(m) * k}, w);
  Buffer<bfloat16_bits> hw(gpu, {int64_t(m) * k});
  convert_to_bfloat16(gpu, int64_t(m) * k, bw.data(), hw.data());
  Buffer<float> xs(gpu, {int64_t(k) * n}), stored(gpu, {int64_t(m) * n}), gathered(gpu, {int64_t(m) * n});
  Buffer<bfloat16_bits> xs16(gpu, {int64_t(k) * n});
  store(xs.data(), xs16.data());
  Buffer<float> partials(gpu, {int64_t(streamed_gemm_workspace_bytes(gpu, m, n, k) / sizeof(float)) + 1});
  StreamedGemmCounts counts;
  ASSERT_TRUE(streamed_gemm(gpu, m, n, k, bw.data(), xs.data(), stored.data(), partials.data(), counts)) << what;
  ASSERT_TRUE(streamed_gemm_gathered(gpu, m, bw.data(), x, gathered.data(), partials.data(), counts)) << what;
  EXPECT_EQ(gathered.download(), stored.download()) << "fp32, " << what;
  ASSERT_TRUE(streamed_gemm(gpu, m, n, k, hw.data(), xs16.data(), stored.data(), partials.data(), counts)) << what;
  ASSERT_TRUE(streamed_gemm_gathered(gpu, m, hw.data(), x, gathered.data(), partials.data(), counts)) << what;
  EXPECT_EQ(gathered.download(), stored.download()) << "bf16, " << what;
}

TEST(nnStreamedGpu, GatheredOperandGivesTheStoredOperandsBits) {
  STREHL_GPU_OR_SKIP(gpu);
  std::vector<Buffer<float>> keep;
  for (const ConvGeometry& g : kGeometries) {
    if (g.columns() > 16) continue;
    const auto image = Buffer<float>::from_host(*gpu, {int64_t(g.n) * g.c * g.h * g.w},
                                                testing::random_values(int64_t(g.n) * g.c * g.h * g.w, 8));
    const ChannelTransform f = batch_norm_transform(*gpu, g.c, PointwiseOp::leaky_relu, 31, keep);
    const Im2colOperand x(g, image.data(), f);
    expect_gathered_equals_stored(*gpu, 37, x, [&](float* to, bfloat16_bits* to16) {
      im2col(*gpu, g, image.data(), to, f);
      im2col(*gpu, g, image.data(), to16, f);
    }, "im2col, " + std::to_string(g.c) + " channels, " + std::to_string(g.columns()) + " columns");
  }
  for (int plane : {1, 4, 16}) {
    const int ca = 64, cb = 64;
    const auto a = Buffer<float>::from_host(*gpu, {ca * plane}, testing::random_values(ca * plane, 9));
    const auto b = Buffer<float>::from_host(*gpu, {cb * plane}, testing::random_values(cb * plane, 10));
    const ChannelTransform ta = batch_norm_transform(*gpu, ca, PointwiseOp::relu, 41, keep);
    const ConcatOperand x(1, plane, a.data(), ca, ta, b.data(), cb, ChannelTransform{}.with_op(PointwiseOp::relu));
    expect_gathered_equals_stored(*gpu, 300, x, [&](float* to, bfloat16_bits* to16) {
      concat_transformed_cnhw(*gpu, x, to);
      concat_transformed_cnhw(*gpu, x, to16);
    }, "concat, " + std::to_string(plane) + " pixels");
  }
}

// im2col on the GPU (with STREHL_IM2COL_FIXED_TAPS the 4 x 4 kernels' own form) against the CPU's: the same values,
// through an eval BatchNorm and LeakyReLU, on the U-Net's first levels at batch 1 and 2 and the geometries above.
TEST(nnStreamedGpu, Im2colGivesTheCpusValues) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  std::vector<Buffer<float>> keep_cpu, keep_gpu;
  std::vector<ConvGeometry> geometries(std::begin(kGeometries), std::end(kGeometries));
  geometries.push_back({1, 4, 64, 64, 4, 4, 2, 1});
  geometries.push_back({2, 16, 32, 32, 4, 4, 2, 1});
  for (const ConvGeometry& g : geometries) {
    const auto image = testing::random_values(int64_t(g.n) * g.c * g.h * g.w, 19);
    const auto on_cpu = Buffer<float>::from_host(*cpu, {int64_t(image.size())}, image);
    const auto on_gpu = Buffer<float>::from_host(*gpu, {int64_t(image.size())}, image);
    const ChannelTransform f_cpu = batch_norm_transform(*cpu, g.c, PointwiseOp::leaky_relu, 23, keep_cpu);
    const ChannelTransform f_gpu = batch_norm_transform(*gpu, g.c, PointwiseOp::leaky_relu, 23, keep_gpu);
    Buffer<float> want(*cpu, {g.rows() * g.columns()}), got(*gpu, {g.rows() * g.columns()});
    im2col(*cpu, g, on_cpu.data(), want.data(), f_cpu);
    im2col(*gpu, g, on_gpu.data(), got.data(), f_gpu);
    EXPECT_EQ(got.download(), want.download()) << "im2col of " << g.c << " x " << g.h << " x " << g.w << ", kernel "
                                                << g.kh << ", batch " << g.n;
  }
}

// The product that leaves its split chunk sums (streamed_gemm_unsummed) against the one that adds them: summed in
// chunk order (SplitSums) they are the same bits, fp32 and bf16, on the deep transposed convolutions' shapes.
TEST(nnStreamedGpu, UnsummedChunksAddUpToTheSummedProduct) {
  STREHL_GPU_OR_SKIP(gpu);
  int split_shapes = 0;
  for (const auto& [m, n, k] : {std::array<int, 3>{8192, 1, 512}, {8192, 4, 1024}, {4096, 16, 1024}, {64, 2, 64}}) {
    const auto w = Buffer<float>::from_host(*gpu, {int64_t(m) * k}, testing::random_values(int64_t(m) * k, 15));
    const auto x = Buffer<float>::from_host(*gpu, {int64_t(k) * n}, testing::random_values(int64_t(k) * n, 16));
    Buffer<bfloat16_bits> w16(*gpu, {int64_t(m) * k}), x16(*gpu, {int64_t(k) * n});
    convert_to_bfloat16(*gpu, int64_t(m) * k, w.data(), w16.data());
    convert_to_bfloat16(*gpu, int64_t(k) * n, x.data(), x16.data());
    Buffer<float> y(*gpu, {int64_t(m) * n}), y_unsummed(*gpu, {int64_t(m) * n});
    Buffer<float> partials(*gpu, {int64_t(streamed_gemm_workspace_bytes(*gpu, m, n, k) / sizeof(float)) + 1});
    StreamedGemmCounts counts;
    for (bool bf16 : {false, true}) {
      const std::string what = std::to_string(m) + " x " + std::to_string(n) + " x " + std::to_string(k) + (bf16 ? ", bf16" : ", fp32");
      SplitSums sums;
      ASSERT_TRUE(bf16 ? streamed_gemm(*gpu, m, n, k, w16.data(), x16.data(), y.data(), partials.data(), counts)
                       : streamed_gemm(*gpu, m, n, k, w.data(), x.data(), y.data(), partials.data(), counts)) << what;
      ASSERT_TRUE(bf16 ? streamed_gemm_unsummed(*gpu, m, n, k, w16.data(), x16.data(), y_unsummed.data(), partials.data(), sums)
                       : streamed_gemm_unsummed(*gpu, m, n, k, w.data(), x.data(), y_unsummed.data(), partials.data(), sums))
          << what;
      ASSERT_EQ(sums.size, int64_t(m) * n) << what;
      ASSERT_EQ(sums.values, sums.splits > 1 ? partials.data() : y_unsummed.data()) << what;
      split_shapes += sums.splits > 1;
      const auto chunks = strehl::testing::download(*gpu, sums.values, size_t(sums.splits * sums.size));
      const SplitSums on_host{chunks.data(), sums.splits, sums.size};
      std::vector<float> added(sums.size);
      for (int64_t i = 0; i < sums.size; ++i) added[i] = on_host(i);
      EXPECT_EQ(added, y.download()) << what << ", " << sums.splits << " chunks";
    }
  }
  EXPECT_GT(split_shapes, 0) << "some shape is split";
}

TEST(nnStreamedGpu, UNetEvalFollowsTheCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  for (bool bf16 : {false, true}) {
    UNetConfig config;
    config.base_width = 8;
    config.gemm = config.streamed = true;
    config.bf16 = bf16;
    const Dims input{1, 4, 64, 64};
    const auto x = testing::random_values(input.count(), 12, 0.f, 1.f);
    EXPECT_LT(relative_l2(testing::unet_eval_output(*gpu, config, input, x), testing::unet_eval_output(*cpu, config, input, x)),
              testing::kLayerParity)
        << (bf16 ? "bf16" : "fp32");
  }
}

}  // namespace
}  // namespace strehl::nn
