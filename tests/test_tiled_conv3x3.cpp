// The tiled 3x3 kernel (nn/tiled_conv3x3.h; the acting policy's trunk on the GPU with STREHL_TILED_CONV3X3=1):
// its CPU twin against the layer's im2col + GEMM forward, the GPU kernel against the twin bit for bit, and the
// shapes it refuses.
#include <cmath>

#include "tests/nn_cases.h"

namespace strehl::nn {
namespace {

using G = TiledConv3x3Geometry;

// The kernel's output on ctx; with `scale` (one h x w plane) the masked-tanh epilogue instead of ReLU.
std::vector<float> tiled_output(const Context& ctx, const G& g, const std::vector<float>& x, const std::vector<float>& w,
                                const std::vector<float>& bias, bool with_bias, bool relu,
                                const std::vector<float>* scale = nullptr) {
  auto bx = Buffer<float>::from_host(ctx, {int64_t(x.size())}, x), bw = Buffer<float>::from_host(ctx, {int64_t(w.size())}, w);
  auto bb = Buffer<float>::from_host(ctx, {int64_t(bias.size())}, bias);
  Buffer<float> bs = scale ? Buffer<float>::from_host(ctx, {int64_t(scale->size())}, *scale) : Buffer<float>{};
  Buffer<float> y(ctx, {int64_t(g.n) * g.out_channels * g.h * g.w});
  tiled_conv3x3_forward(ctx, g, bx.data(), bw.data(), {with_bias ? bb.data() : nullptr, relu, scale ? bs.data() : nullptr},
                        y.data());
  return y.download();
}

// A pixel mask of ones and zeros, as the policy's valid actuators.
std::vector<float> pixel_mask(const G& g) {
  std::vector<float> m(size_t(g.h) * g.w);
  for (size_t p = 0; p < m.size(); ++p) m[p] = p % 7 == 3 ? 0.f : 1.f;
  return m;
}

// The policy's shapes (10 -> 64, 64 -> 64 and the heads' 64 -> 1 on 40 x 40), partial tiles, fewer input channels
// than the kernel's eight groups, one group of outputs, one output channel, a small batch; rows staged by 16-byte
// copies (widths of a multiple of 4, partial tiles among them) and by 4-byte ones, weights either way (C x 9 a multiple
// of 4 or not), in every pairing.
const G kCases[] = {{1, 64, 40, 40, 64}, {1, 10, 40, 40, 64}, {1, 64, 40, 40, 1}, {2, 5, 9, 11, 16},
                    {3, 64, 7, 13, 8},   {1, 17, 16, 3, 24},  {4, 3, 11, 6, 1},   {2, 12, 10, 20, 8},
                    {1, 10, 16, 16, 1}};

std::string describe(const G& g) {
  return std::to_string(g.n) + " x " + std::to_string(g.channels) + " x " + std::to_string(g.h) + " x " +
         std::to_string(g.w) + " -> " + std::to_string(g.out_channels);
}

TEST(nnTiledConv3x3, CpuTwinEqualsTheGemmForward) {
  auto ctx = strehl::testing::cpu_context();
  for (const G& g : kCases)
    for (int variant = 0; variant < 3; ++variant) {  // bias + ReLU, ReLU without bias, bias without ReLU
      const bool bias = variant != 1, relu = variant != 2;
      ParameterSlab slab;
      Conv2dConfig config{g.channels, g.out_channels, 3, 1, 1, bias, Initialiser::normal(0.f, 0.3f),
                          Initialiser::normal(0.f, 0.3f)};
      config.relu = relu;
      config.small_batch_gemm = true;
      Conv2d conv(slab, "conv", config);
      slab.allocate(*ctx);
      slab.initialise(3);
      const Dims xd{g.n, g.channels, g.h, g.w};
      auto x = testing::random_values(xd.count(), 4);
      ConstTensor want = conv.forward(*ctx, {x.data(), xd});
      std::vector<float> got(want.dims.count(), -7.f);
      tiled_conv3x3_forward(*ctx, g, x.data(), slab.value(slab.find("conv.weight")),
                            {bias ? slab.value(slab.find("conv.bias")) : nullptr, relu}, got.data());
      int positive = 0, negative = 0;
      for (int64_t i = 0; i < want.dims.count(); ++i) {
        ASSERT_NEAR(got[i], want.data[i], 1e-5f * (1.f + std::fabs(want.data[i]))) << describe(g) << ", output " << i;
        positive += want.data[i] > 0.f;
        negative += want.data[i] < 0.f;
      }
      EXPECT_GT(positive, 0) << describe(g);
      EXPECT_EQ(negative > 0, !relu) << describe(g) << ": ReLU " << relu;
    }
}

// The masked-tanh epilogue (the policy's mean head to its action): tanh of the plain output times the mask.
TEST(nnTiledConv3x3, MaskedTanhEpilogueIsTanhOfTheOutputTimesTheMask) {
  auto ctx = strehl::testing::cpu_context();
  for (const G& g : {G{1, 64, 40, 40, 1}, G{2, 5, 9, 11, 1}}) {
    const auto x = testing::random_values(int64_t(g.n) * g.channels * g.h * g.w, 7);
    const auto w = testing::random_values(int64_t(g.out_channels) * g.channels * 9, 8, -0.3f, 0.3f);
    const auto bias = testing::random_values(g.out_channels, 9), mask = pixel_mask(g);
    const auto plain = tiled_output(*ctx, g, x, w, bias, true, false);
    const auto got = tiled_output(*ctx, g, x, w, bias, true, false, &mask);
    int masked = 0;
    for (size_t i = 0; i < got.size(); ++i) {
      const float m = mask[i % mask.size()];
      ASSERT_EQ(got[i], std::tanh(plain[i]) * m) << describe(g) << ", output " << i;
      masked += m == 0.f;
    }
    EXPECT_GT(masked, 0);
  }
}

TEST(nnTiledConv3x3, RefusesShapesItDoesNotTake) {
  auto ctx = strehl::testing::cpu_context();
  EXPECT_TRUE((G{1, 64, 40, 40, 64}.fits()));
  EXPECT_FALSE((G{1, 65, 40, 40, 64}.fits()));  // the patch and weights would not fit shared memory
  EXPECT_FALSE((G{1, 64, 40, 40, 12}.fits()));  // not a multiple of the block's 8 outputs
  EXPECT_TRUE((G{1, 64, 40, 40, 1}.fits()));  // the policy's heads
  std::vector<float> x(65 * 4 * 4), w(8 * 65 * 9), y(8 * 4 * 4);
  try {
    tiled_conv3x3_forward(*ctx, {1, 65, 4, 4, 8}, x.data(), w.data(), {}, y.data());
    ADD_FAILURE() << "65 input channels were taken";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("1 to 64 input channels"), std::string::npos) << e.what();
  }
}

TEST(nnTiledConv3x3Gpu, KernelGivesItsCpuTwinsBits) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  for (const G& g : kCases) {
    const auto x = testing::random_values(int64_t(g.n) * g.channels * g.h * g.w, 7);
    const auto w = testing::random_values(int64_t(g.out_channels) * g.channels * 9, 8, -0.3f, 0.3f);
    const auto bias = testing::random_values(g.out_channels, 9);
    for (bool relu : {false, true})
      for (bool with_bias : {false, true}) {
        const auto want = tiled_output(*cpu, g, x, w, bias, with_bias, relu);
        const auto got = tiled_output(*gpu, g, x, w, bias, with_bias, relu);
        EXPECT_EQ(got, want) << describe(g) << (relu ? ", ReLU" : "") << (with_bias ? ", bias" : "") << ": "
                             << strehl::testing::worst_difference(got, want, 0.0);
      }
    if (g.out_channels != 1) continue;
    // The masked tanh: the same sums, then the device's tanhf against the host's (within a few ulps).
    const auto mask = pixel_mask(g);
    const auto want = tiled_output(*cpu, g, x, w, bias, true, false, &mask);
    const auto got = tiled_output(*gpu, g, x, w, bias, true, false, &mask);
    EXPECT_LT(strehl::testing::relative_l2(got, want), 1e-6) << describe(g) << ", masked tanh";
  }
}

}  // namespace
}  // namespace strehl::nn
