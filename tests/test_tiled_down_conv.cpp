// The tiled down kernel (nn/tiled_down_conv.h; the U-Net's fp32 down levels at batch 1 on the GPU with
// STREHL_TILED_DOWN_CONV=1): its CPU twin against the layer's im2col + GEMM forward with the same input transform, the
// GPU kernel against the twin bit for bit, and the shapes it refuses.
#include <cmath>

#include "nn/tiled_down_conv.h"
#include "tests/nn_cases.h"

namespace strehl::nn {
namespace {

using G = TiledDownConvGeometry;

// The paper U-Net's down.0-2 (4 -> 64 on 64 x 64, 64 -> 128 on 32, 128 -> 256 on 16), partial tiles (5 x 6 and 3 x 2
// outputs), fewer input channels than the kernel's eight groups, a 1 x 2 output, one group of outputs.
const G kCases[] = {{4, 64, 64, 64}, {64, 32, 32, 128}, {128, 16, 16, 256}, {5, 10, 12, 16}, {17, 6, 4, 8}, {3, 2, 4, 8}};

std::string describe(const G& g) {
  return std::to_string(g.channels) + " x " + std::to_string(g.h) + " x " + std::to_string(g.w) + " -> " +
         std::to_string(g.out_channels);
}

// An eval BatchNorm then LeakyReLU on ctx (the down levels' input transform), its constants kept alive by `keep`.
ChannelTransform batch_norm_leaky(const Context& ctx, int channels, std::vector<Buffer<float>>& keep) {
  keep.clear();
  keep.push_back(Buffer<float>::from_host(ctx, {channels}, testing::random_values(channels, 11, -0.3f, 0.3f)));
  keep.push_back(Buffer<float>::from_host(ctx, {channels}, testing::random_values(channels, 12, 0.5f, 2.f)));
  keep.push_back(Buffer<float>::from_host(ctx, {channels}, testing::random_values(channels, 13, 0.5f, 1.5f)));
  keep.push_back(Buffer<float>::from_host(ctx, {channels}, testing::random_values(channels, 14, -0.2f, 0.2f)));
  return ChannelTransform{keep[0].data(), keep[1].data(), keep[2].data(), keep[3].data(), 1e-5f}.with_op(
      PointwiseOp::leaky_relu, 0.2f);
}

std::vector<float> down_output(const Context& ctx, const G& g, const std::vector<float>& x, const std::vector<float>& w,
                               bool transformed) {
  std::vector<Buffer<float>> keep;
  const ChannelTransform input = transformed ? batch_norm_leaky(ctx, g.channels, keep) : ChannelTransform{};
  auto bx = Buffer<float>::from_host(ctx, {int64_t(x.size())}, x), bw = Buffer<float>::from_host(ctx, {int64_t(w.size())}, w);
  Buffer<float> laid(ctx, {int64_t(w.size())}), y(ctx, {int64_t(g.out_channels) * g.out_h() * g.out_w()});
  lay_out_down_weights(ctx, g.out_channels, g.channels, bw.data(), laid.data());
  tiled_down_conv_forward(ctx, g, bx.data(), bw.data(), laid.data(), input, y.data());
  return y.download();
}

TEST(nnTiledDownConv, CpuTwinEqualsTheGemmForward) {
  auto ctx = strehl::testing::cpu_context();
  for (const G& g : kCases)
    for (bool transformed : {false, true}) {
      ParameterSlab slab;
      Conv2dConfig config{g.channels, g.out_channels, 4, 2, 1, false, Initialiser::normal(0.f, 0.3f)};
      config.gemm = true;
      Conv2d conv(slab, "conv", config);
      slab.allocate(*ctx);
      slab.initialise(3);
      const Dims xd{1, g.channels, g.h, g.w};
      const auto x = testing::random_values(xd.count(), 4);
      std::vector<Buffer<float>> keep;
      const ChannelTransform input = transformed ? batch_norm_leaky(*ctx, g.channels, keep) : ChannelTransform{};
      ConstTensor want = conv.forward_inference(*ctx, {x.data(), xd}, input);
      ASSERT_EQ(want.dims.count(), int64_t(g.out_channels) * g.out_h() * g.out_w());
      std::vector<float> got(want.dims.count(), -7.f);
      tiled_down_conv_forward(*ctx, g, x.data(), slab.value(slab.find("conv.weight")), nullptr, input, got.data());
      double largest = 0;
      // sums of up to 2048 products in another order: float rounding of about 1e-5 (a wrong tap moves an output by ~0.1)
      for (int64_t i = 0; i < want.dims.count(); ++i) {
        ASSERT_NEAR(got[i], want.data[i], 4e-5f * (1.f + std::fabs(want.data[i]))) << describe(g) << ", output " << i;
        largest = std::max(largest, double(std::fabs(want.data[i])));
      }
      EXPECT_GT(largest, 0.1) << describe(g);
    }
}

TEST(nnTiledDownConv, RefusesShapesItDoesNotTake) {
  EXPECT_TRUE((G{128, 16, 16, 256}.fits()));
  EXPECT_FALSE((G{129, 16, 16, 256}.fits()));  // the patch and weights would not fit shared memory
  EXPECT_FALSE((G{64, 15, 16, 128}.fits()));   // an odd height
  EXPECT_FALSE((G{64, 16, 14, 128}.fits()));   // a width its 16-byte copies do not take
  EXPECT_FALSE((G{64, 16, 16, 12}.fits()));    // not a multiple of the block's 8 outputs
  auto ctx = strehl::testing::cpu_context();
  std::vector<float> x(129 * 4 * 4), w(8 * 129 * 16), y(8 * 2 * 2);
  try {
    tiled_down_conv_forward(*ctx, {129, 4, 4, 8}, x.data(), w.data(), nullptr, {}, y.data());
    ADD_FAILURE() << "129 input channels were taken";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("1 to 128 input channels"), std::string::npos) << e.what();
  }
}

TEST(nnTiledDownConv, WeightsLaidOutByGroupChannelTapAndOutput) {
  auto ctx = strehl::testing::cpu_context();
  const int out = 16, in = 3;
  std::vector<float> w(out * in * 16), laid(w.size(), -1.f);
  for (size_t i = 0; i < w.size(); ++i) w[i] = float(i);
  lay_out_down_weights(*ctx, out, in, w.data(), laid.data());
  for (int k = 0; k < out; ++k)
    for (int c = 0; c < in; ++c)
      for (int tap = 0; tap < 16; ++tap)
        ASSERT_EQ(laid[((size_t(k / 8) * in + c) * 16 + tap) * 8 + k % 8], w[(size_t(k) * in + c) * 16 + tap])
            << "output " << k << ", channel " << c << ", tap " << tap;
}

TEST(nnTiledDownConvGpu, KernelGivesItsCpuTwinsBits) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  for (const G& g : kCases) {
    const auto x = testing::random_values(int64_t(g.channels) * g.h * g.w, 7);
    const auto w = testing::random_values(int64_t(g.out_channels) * g.channels * 16, 8, -0.3f, 0.3f);
    for (bool transformed : {false, true}) {
      const auto want = down_output(*cpu, g, x, w, transformed);
      const auto got = down_output(*gpu, g, x, w, transformed);
      EXPECT_EQ(got, want) << describe(g) << (transformed ? ", BatchNorm and LeakyReLU" : "") << ": "
                           << strehl::testing::worst_difference(got, want, 0.0);
    }
  }
}

}  // namespace
}  // namespace strehl::nn
