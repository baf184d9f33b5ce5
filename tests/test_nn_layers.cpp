// nn/ layers on the CPU: every backward against central finite differences, batch-norm statistics
// against their formulas, and the shape errors.
#include <cmath>

#include "tests/nn_cases.h"

namespace strehl::nn {
namespace {

using testing::check_gradients;
using testing::kFiniteDifference;

TEST(nnLayers, EveryBackwardMatchesFiniteDifferences) {
  for (const auto& c : testing::layer_cases()) {
    auto e = check_gradients(c.factory, c.input, testing::case_input(c), c.eps);
    EXPECT_LT(e.input, kFiniteDifference) << c.name << ": input gradient";
    EXPECT_LT(e.parameters, kFiniteDifference) << c.name << ": parameter gradient of " << e.worst;
  }
}

TEST(nnLayers, ConvMatchesDirectSum) {
  // One output pixel by hand: conv 2->1, 3x3, stride 2, padding 1 on a 5x5 image.
  auto ctx = strehl::testing::cpu_context();
  ParameterSlab slab;
  Conv2d conv(slab, "conv", {2, 1, 3, 2, 1, true, Initialiser::normal(0.f, 1.f), Initialiser::constant(0.25f)});
  slab.allocate(*ctx);
  slab.initialise(1);
  auto x = testing::random_values(2 * 25, 5);
  ConstTensor y = conv.forward(*ctx, {x.data(), {1, 2, 5, 5}});
  ASSERT_EQ(y.dims, (Dims{1, 1, 3, 3}));
  const float* w = slab.value(slab.find("conv.weight"));
  for (int oy = 0; oy < 3; ++oy)
    for (int ox = 0; ox < 3; ++ox) {
      double sum = 0.25;
      for (int c = 0; c < 2; ++c)
        for (int ky = 0; ky < 3; ++ky)
          for (int kx = 0; kx < 3; ++kx) {
            int iy = oy * 2 - 1 + ky, ix = ox * 2 - 1 + kx;
            if (iy >= 0 && iy < 5 && ix >= 0 && ix < 5) sum += w[(c * 3 + ky) * 3 + kx] * x[(c * 5 + iy) * 5 + ix];
          }
      EXPECT_NEAR(y.data[oy * 3 + ox], sum, 1e-5);
    }
}

// The GPU's one-output-channel formulation (tap_convolution.h), run on the CPU, against Conv2d's
// im2col path: forward, input gradient and weight gradient, with and without padding.
TEST(nnLayers, TapConvolutionMatchesTheConvolution) {
  auto ctx = strehl::testing::cpu_context();
  for (int padding : {1, 0}) {
    const TapGeometry g{3, 5, 6, 7, 3, padding};
    ParameterSlab slab;
    Conv2d conv(slab, "conv", {g.channels, 1, 3, 1, padding, true, Initialiser::normal(0.f, 1.f),
                               Initialiser::constant(0.3f)});
    slab.allocate(*ctx);
    slab.initialise(4);
    const Dims xd{g.n, g.channels, g.h, g.w};
    auto x = testing::random_values(xd.count(), 6);
    ConstTensor y = conv.forward(*ctx, {x.data(), xd});
    auto dy = testing::random_values(y.dims.count(), 7);
    slab.zero_grad();
    ConstTensor dx = conv.backward(*ctx, {x.data(), xd}, {dy.data(), y.dims});
    const float* w = slab.value(slab.find("conv.weight"));
    const float* dw = slab.grad(slab.find("conv.weight"));
    ASSERT_EQ(y.dims, (Dims{g.n, 1, g.out_h(), g.out_w()}));

    std::vector<float> taps(g.taps_count()), partials(g.partials_count()), ty(y.dims.count()), tdx(xd.count());
    std::vector<float> tdw(g.channels * 9, 0.f);
    const float bias = 0.3f;
    tap_conv_forward(*ctx, g, x.data(), w, &bias, taps.data(), ty.data());
    tap_conv_backward(*ctx, g, x.data(), w, dy.data(), taps.data(), partials.data(), tdw.data(), tdx.data());
    for (int64_t i = 0; i < y.dims.count(); ++i) ASSERT_NEAR(ty[i], y.data[i], 1e-5) << "padding " << padding << ", y " << i;
    for (int64_t i = 0; i < xd.count(); ++i) ASSERT_NEAR(tdx[i], dx.data[i], 1e-5) << "padding " << padding << ", dx " << i;
    for (int i = 0; i < g.channels * 9; ++i) ASSERT_NEAR(tdw[i], dw[i], 1e-4) << "padding " << padding << ", dw " << i;
  }
}

// The critics' d/d action: one input channel's gradient by a tap convolution of dy with the
// flipped weights equals that channel of the whole input gradient, through the fused ReLU, in both
// layouts, and the parameter gradients are the same.
TEST(nnLayers, InputChannelBackwardIsThatChannelOfTheInputGradient) {
  auto ctx = strehl::testing::cpu_context();
  for (bool last : {false, true}) {
    const Dims xd{2, 5, 6, 7};
    const int channel = 4;
    ParameterSlab slab;
    Conv2dConfig config{xd.c, 3, 3, 1, 1, true, Initialiser::normal(0.f, 1.f), Initialiser::constant(0.1f)};
    config.relu = true;
    config.channels_last = last;
    Conv2d conv(slab, "conv", config);
    slab.allocate(*ctx);
    slab.initialise(5);
    auto x = testing::random_values(xd.count(), 8);  // the layout does not matter to random values
    ConstTensor y = conv.forward(*ctx, {x.data(), xd});
    auto dy = testing::random_values(y.dims.count(), 9);
    slab.zero_grad();
    ConstTensor dx = conv.backward(*ctx, {x.data(), xd}, {dy.data(), y.dims});
    const std::vector<float> dx_all(dx.data, dx.data + xd.count());
    const std::vector<float> grads_all(slab.grads(), slab.grads() + slab.parameter_count());
    slab.zero_grad();
    ConstTensor dc = conv.input_channel_backward(*ctx, {x.data(), xd}, {dy.data(), y.dims}, channel);
    ASSERT_EQ(dc.dims, (Dims{xd.n, 1, xd.h, xd.w}));
    double norm = 0;
    for (int n = 0; n < xd.n; ++n)
      for (int p = 0; p < xd.h * xd.w; ++p) {
        const float want = last ? dx_all[(int64_t(n) * xd.h * xd.w + p) * xd.c + channel]
                                : dx_all[(int64_t(n) * xd.c + channel) * xd.h * xd.w + p];
        ASSERT_NEAR(dc.data[n * xd.h * xd.w + p], want, 1e-5) << (last ? "NHWC" : "NCHW") << ", sample " << n << ", pixel " << p;
        norm += std::fabs(want);
      }
    EXPECT_GT(norm, 1.0);
    for (int64_t i = 0; i < slab.parameter_count(); ++i) ASSERT_EQ(slab.grads()[i], grads_all[i]) << "gradient " << i;
  }
}

// The direct kernel (direct_convolution.h; the small-batch GPU path with STREHL_DIRECT_CONV=1), run here on the CPU,
// against the layer's im2col + GEMM forward: strides, padding, output channels that are not a
// multiple of its four per thread, bias and ReLU, both layouts.
TEST(nnLayers, DirectConvolutionEqualsTheGemmForward) {
  auto ctx = strehl::testing::cpu_context();
  struct Case {
    Dims x;
    int out, kernel, stride, padding;
    bool bias, relu, last;
  };
  const Case cases[] = {{{1, 10, 7, 6}, 8, 3, 1, 1, true, true, false},  {{2, 5, 6, 7}, 6, 3, 1, 1, true, true, true},
                        {{1, 3, 8, 8}, 5, 4, 2, 1, false, false, false}, {{3, 4, 9, 5}, 7, 2, 3, 0, true, false, true},
                        {{1, 6, 5, 5}, 1, 3, 1, 1, true, false, false}};
  for (const Case& k : cases) {
    ParameterSlab slab;
    Conv2dConfig config{k.x.c, k.out, k.kernel, k.stride, k.padding, k.bias, Initialiser::normal(0.f, 1.f),
                        Initialiser::normal(0.f, 1.f)};
    config.relu = k.relu;
    config.channels_last = k.last;
    Conv2d conv(slab, "conv", config);
    slab.allocate(*ctx);
    slab.initialise(3);
    auto x = testing::random_values(k.x.count(), 4);
    ConstTensor want = conv.forward(*ctx, {x.data(), k.x});
    std::vector<float> got(want.dims.count(), -7.f);
    const DirectConvGeometry g{k.x.n, k.x.c, k.x.h, k.x.w, k.out, k.kernel, k.stride, k.padding, k.last};
    ASSERT_EQ(int64_t(g.n) * k.out * g.out_h() * g.out_w(), want.dims.count());
    direct_conv_forward(*ctx, g, x.data(), slab.value(slab.find("conv.weight")),
                        k.bias ? slab.value(slab.find("conv.bias")) : nullptr, k.relu, got.data());
    int positive = 0;
    for (int64_t i = 0; i < want.dims.count(); ++i) {
      ASSERT_NEAR(got[i], want.data[i], 1e-5f * (1.f + std::fabs(want.data[i]))) << k.x.str() << " -> " << k.out << ", " << i;
      positive += want.data[i] > 0.f;
    }
    EXPECT_GT(positive, 0) << k.x.str();
  }
}

// The direct kernel on the GPU (its shared-memory tiles) against its CPU loop on the same inputs: the
// policy's batch-1 shapes (trunk and heads), partial tiles and output groups, a batch of 3, stride 2,
// one output channel, both layouts.
std::vector<float> direct_conv_output(const Context& ctx, const DirectConvGeometry& g, const std::vector<float>& x,
                                      const std::vector<float>& w, const std::vector<float>& bias, bool relu) {
  auto bx = Buffer<float>::from_host(ctx, {int64_t(x.size())}, x), bw = Buffer<float>::from_host(ctx, {int64_t(w.size())}, w);
  auto bb = Buffer<float>::from_host(ctx, {int64_t(bias.size())}, bias);
  Buffer<float> y(ctx, {int64_t(g.n) * g.out_channels * g.out_h() * g.out_w()});
  direct_conv_forward(ctx, g, bx.data(), bw.data(), bb.data(), relu, y.data());
  return y.download();
}

TEST(nnDirectConvGpu, KernelFollowsTheCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  const DirectConvGeometry cases[] = {{1, 64, 40, 40, 64, 3, 1, 1, false}, {1, 10, 40, 40, 64, 3, 1, 1, false},
                                      {1, 64, 40, 40, 64, 3, 1, 1, true},  {3, 5, 7, 6, 13, 3, 1, 1, false},
                                      {2, 12, 9, 11, 6, 4, 2, 1, true},    {1, 3, 16, 16, 1, 5, 1, 2, false},
                                      {1, 64, 40, 40, 1, 3, 1, 1, false},  {2, 64, 40, 40, 1, 3, 1, 1, true}};
  for (const DirectConvGeometry& g : cases) {
    const auto x = testing::random_values(int64_t(g.n) * g.channels * g.h * g.w, 7);
    const auto w = testing::random_values(int64_t(g.out_channels) * g.channels * g.kernel * g.kernel, 8);
    const auto bias = testing::random_values(g.out_channels, 9);
    for (bool relu : {false, true}) {
      const auto want = direct_conv_output(*cpu, g, x, w, bias, relu), got = direct_conv_output(*gpu, g, x, w, bias, relu);
      EXPECT_LT(strehl::testing::relative_l2(got, want), 1e-6)
          << g.n << " x " << g.channels << " x " << g.h << " x " << g.w << " -> " << g.out_channels << ", kernel "
          << g.kernel << ", stride " << g.stride << (g.channels_last ? ", NHWC" : ", NCHW") << (relu ? ", ReLU" : "");
    }
  }
}

// The thin kernels' CPU twin (thin_convolution.h; the GPU path with STREHL_THIN_CONV=1) against the
// layer's im2col + GEMM: forward with bias and ReLU, without bias, without ReLU; the weight gradient,
// which adds to what dw holds. Heights that are not a multiple of the kernels' bands, one sample.
TEST(nnLayers, ThinConvolutionEqualsTheGemmConvolution) {
  auto ctx = strehl::testing::cpu_context();
  // the last three: the weight gradient only, in chunks of 16 input channels (the last one partial), and
  // with 2 samples a block (129 samples x 2 row splits x 4 chunks over the kernel's 512 blocks)
  const ThinConvGeometry cases[] = {{2, 10, 9, 12, 16}, {1, 11, 5, 4, 8}, {3, 3, 13, 8, 24},
                                    {2, 20, 6, 8, 16},  {3, 32, 5, 4, 8}, {129, 64, 4, 4, 8}};
  for (const ThinConvGeometry& g : cases) {
    ASSERT_TRUE(g.weight_gradient_fits());
    ASSERT_EQ(g.fits(), g.channels <= ThinConvGeometry::kMaxChannels);
    const Dims xd{g.n, g.channels, g.h, g.w};
    for (int variant = 0; variant < 3 && g.fits(); ++variant) {  // bias + ReLU, ReLU without bias, bias without ReLU
      const bool bias = variant != 1, relu = variant != 2;
      ParameterSlab slab;
      Conv2dConfig config{g.channels, g.out_channels, 3, 1, 1, bias, Initialiser::normal(0.f, 1.f),
                          Initialiser::normal(0.f, 1.f)};
      config.relu = relu;
      Conv2d conv(slab, "conv", config);
      slab.allocate(*ctx);
      slab.initialise(11);
      auto x = testing::random_values(xd.count(), 12);
      ConstTensor want = conv.forward(*ctx, {x.data(), xd});
      std::vector<float> got(want.dims.count(), -7.f);
      thin_conv_forward(*ctx, g, x.data(), slab.value(slab.find("conv.weight")),
                        bias ? slab.value(slab.find("conv.bias")) : nullptr, relu, got.data());
      int positive = 0;
      for (int64_t i = 0; i < want.dims.count(); ++i) {
        ASSERT_NEAR(got[i], want.data[i], 1e-5f * (1.f + std::fabs(want.data[i]))) << xd.str() << ", variant " << variant << ", " << i;
        positive += want.data[i] > 0.f;
      }
      EXPECT_GT(positive, 0);
      EXPECT_LT(positive, want.dims.count());
    }
    // the weight gradient of a plain layer (no ReLU: dy is the gradient behind it)
    ParameterSlab slab;
    Conv2d conv(slab, "conv", {g.channels, g.out_channels, 3, 1, 1, false, Initialiser::normal(0.f, 1.f)});
    slab.allocate(*ctx);
    slab.initialise(13);
    auto x = testing::random_values(xd.count(), 14);
    ConstTensor y = conv.forward(*ctx, {x.data(), xd});
    auto dz = testing::random_values(y.dims.count(), 15);
    slab.zero_grad();
    conv.backward(*ctx, {x.data(), xd}, {dz.data(), y.dims}, InputGrad::skip);
    const float* want = slab.grad(slab.find("conv.weight"));
    const int64_t count = int64_t(g.out_channels) * g.channels * 9;
    std::vector<float> dw(count, 0.f), partials(g.partials_count());
    thin_conv_weight_gradient(*ctx, g, x.data(), dz.data(), partials.data(), dw.data());
    for (int64_t i = 0; i < count; ++i) ASSERT_NEAR(dw[i], want[i], 1e-4 * (1 + std::fabs(want[i]))) << xd.str() << ", dw " << i;
    const std::vector<float> once = dw;
    thin_conv_weight_gradient(*ctx, g, x.data(), dz.data(), partials.data(), dw.data());  // adds
    for (int64_t i = 0; i < count; ++i)
      ASSERT_NEAR(dw[i], 2 * once[i], 1e-5 * (1 + std::fabs(once[i]))) << xd.str() << ", dw " << i << " added";
  }
  const ThinConvGeometry wide{1, 17, 8, 8, 8}, odd_width{1, 3, 8, 6, 8}, odd_outputs{1, 3, 8, 8, 12};
  EXPECT_FALSE(wide.fits());
  EXPECT_TRUE(wide.weight_gradient_fits());
  EXPECT_FALSE(odd_width.weight_gradient_fits());
  EXPECT_FALSE(odd_outputs.weight_gradient_fits());
}

// The thin kernels on the GPU against their CPU twin on the same inputs: the SAC first stages' shapes
// (10 and 11 -> 64 on 40 x 40, a few samples), a height off the bands, bias and ReLU or neither, and the
// weight gradient of wider layers. The twin sums in the kernels' order with fmaf, so the bits are the same.
TEST(nnThinConvGpu, KernelsGiveTheCpuTwinsBits) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  // the last two: the weight gradient only (the trunks' 64 -> 64 layer; 2 samples a block, 2 chunks)
  const ThinConvGeometry cases[] = {{6, 11, 40, 40, 64}, {5, 10, 40, 40, 64}, {3, 3, 13, 8, 24},
                                    {2, 16, 7, 64, 64},  {4, 64, 40, 40, 64}, {257, 20, 4, 8, 16}};
  for (const ThinConvGeometry& g : cases) {
    const int64_t xs = int64_t(g.n) * g.channels * g.h * g.w, ys = int64_t(g.n) * g.out_channels * g.h * g.w;
    const int64_t ws = int64_t(g.out_channels) * g.channels * 9;
    const auto x = testing::random_values(xs, 21), w = testing::random_values(ws, 22);
    const auto bias = testing::random_values(g.out_channels, 23), dz = testing::random_values(ys, 24);
    const auto dw0 = testing::random_values(ws, 25);
    auto run = [&](const Context& ctx, bool relu, std::vector<float>& y, std::vector<float>& dw) {
      auto bx = Buffer<float>::from_host(ctx, {xs}, x), bw = Buffer<float>::from_host(ctx, {ws}, w);
      auto bb = Buffer<float>::from_host(ctx, {g.out_channels}, bias), bdz = Buffer<float>::from_host(ctx, {ys}, dz);
      auto bdw = Buffer<float>::from_host(ctx, {ws}, dw0);
      Buffer<float> by(ctx, {ys}), partials(ctx, {g.partials_count()});
      if (g.fits()) thin_conv_forward(ctx, g, bx.data(), bw.data(), relu ? bb.data() : nullptr, relu, by.data());
      else ctx.fill_zero(by.data(), sizeof(float) * ys);
      thin_conv_weight_gradient(ctx, g, bx.data(), bdz.data(), partials.data(), bdw.data());
      y = by.download();
      dw = bdw.download();
    };
    for (bool relu : {true, false}) {
      std::vector<float> y_cpu, dw_cpu, y_gpu, dw_gpu;
      run(*cpu, relu, y_cpu, dw_cpu);
      run(*gpu, relu, y_gpu, dw_gpu);
      const std::string what = std::to_string(g.n) + " x " + std::to_string(g.channels) + " x " + std::to_string(g.h) +
                               " x " + std::to_string(g.w) + " -> " + std::to_string(g.out_channels) + (relu ? ", ReLU" : "");
      EXPECT_LT(strehl::testing::relative_l2(y_gpu, y_cpu), 1e-6) << what << ": forward";
      EXPECT_LT(strehl::testing::relative_l2(dw_gpu, dw_cpu), 1e-6) << what << ": weight gradient";
      EXPECT_EQ(y_gpu, y_cpu) << what << ": forward bits, " << strehl::testing::worst_difference(y_gpu, y_cpu, 0.0);
      EXPECT_EQ(dw_gpu, dw_cpu) << what << ": weight gradient bits, " << strehl::testing::worst_difference(dw_gpu, dw_cpu, 0.0);
    }
  }
}

TEST(nnLayers, ConvBackwardCanSkipTheParameterGradients) {
  testing::expect_conv_skips_parameter_gradients(*strehl::testing::cpu_context());
}

TEST(nnLayers, TransposedConvIsTheAdjointOfConv) {
  // <conv(x), y> = <x, conv^T(y)> with the same weight tensor (PyTorch's definition of ConvTranspose2d).
  auto ctx = strehl::testing::cpu_context();
  ParameterSlab slab;
  Conv2d conv(slab, "conv", {3, 2, 4, 2, 1, false, Initialiser::normal(0.f, 1.f)});
  ConvTranspose2d deconv(slab, "deconv", {2, 3, 4, 2, 1, false, Initialiser::zeros()});
  slab.allocate(*ctx);
  slab.initialise(2);
  ctx->copy_on_device(slab.value(slab.find("deconv.weight")), slab.value(slab.find("conv.weight")), 3 * 2 * 16 * 4);
  auto x = testing::random_values(3 * 64, 1), y = testing::random_values(2 * 16, 2);
  ConstTensor cx = conv.forward(*ctx, {x.data(), {1, 3, 8, 8}});
  ConstTensor ty = deconv.forward(*ctx, {y.data(), {1, 2, 4, 4}});
  ASSERT_EQ(ty.dims, (Dims{1, 3, 8, 8}));  // (4 - 1) * 2 - 2 + 4
  double left = 0, right = 0;
  for (int i = 0; i < 32; ++i) left += double(cx.data[i]) * y[i];
  for (int i = 0; i < 192; ++i) right += double(x[i]) * ty.data[i];
  EXPECT_NEAR(left, right, 1e-4 * std::abs(left));
}

TEST(nnLayers, BatchNormTrainingUpdatesRunningStatisticsLikePyTorch) {
  auto ctx = strehl::testing::cpu_context();
  ParameterSlab slab;
  BatchNorm2d bn(slab, "bn", 2);
  slab.allocate(*ctx);
  slab.initialise(0);
  const Dims d{3, 2, 2, 2};
  auto x = testing::random_values(d.count(), 9, -2.f, 3.f);
  ConstTensor y = bn.forward(*ctx, {x.data(), d});
  for (int c = 0; c < 2; ++c) {
    double sum = 0, squares = 0;
    for (int n = 0; n < 3; ++n)
      for (int i = 0; i < 4; ++i) sum += x[(n * 2 + c) * 4 + i];
    double mean = sum / 12;
    for (int n = 0; n < 3; ++n)
      for (int i = 0; i < 4; ++i) squares += std::pow(x[(n * 2 + c) * 4 + i] - mean, 2);
    EXPECT_NEAR(slab.value(slab.find("bn.running_mean"))[c], 0.1 * mean, 1e-6);
    EXPECT_NEAR(slab.value(slab.find("bn.running_var"))[c], 0.9 + 0.1 * squares / 11, 1e-6);  // unbiased
    for (int n = 0; n < 3; ++n)
      for (int i = 0; i < 4; ++i) {
        int k = (n * 2 + c) * 4 + i;
        EXPECT_NEAR(y.data[k], (x[k] - mean) / std::sqrt(squares / 12 + 1e-5), 1e-5);  // weight 1, bias 0
      }
  }
}

TEST(nnLayers, BatchNormEvalUsesTheRunningStatistics) {
  auto ctx = strehl::testing::cpu_context();
  ParameterSlab slab;
  BatchNorm2d bn(slab, "bn", 2);
  slab.allocate(*ctx);
  const float mean[2] = {0.5f, -1.f}, var[2] = {4.f, 0.25f}, gamma[2] = {1.5f, -0.5f}, beta[2] = {0.1f, 2.f};
  for (int c = 0; c < 2; ++c) {
    slab.value(slab.find("bn.running_mean"))[c] = mean[c];
    slab.value(slab.find("bn.running_var"))[c] = var[c];
    slab.value(slab.find("bn.weight"))[c] = gamma[c];
    slab.value(slab.find("bn.bias"))[c] = beta[c];
  }
  bn.set_training(false);
  const Dims d{2, 2, 3, 1};
  auto x = testing::random_values(d.count(), 4, -3.f, 3.f);
  ConstTensor y = bn.forward(*ctx, {x.data(), d});
  for (int k = 0; k < 12; ++k) {
    int c = k / 3 % 2;
    EXPECT_NEAR(y.data[k], (x[k] - mean[c]) / std::sqrt(var[c] + 1e-5) * gamma[c] + beta[c], 1e-5);
  }
  EXPECT_EQ(slab.value(slab.find("bn.running_mean"))[0], 0.5f);  // eval leaves the statistics alone
}

// A channel's transform with its constants read once (what im2col applies on the GPU) against the per-value form,
// bit for bit: BatchNorm, bias, each activation, and each alone.
TEST(nnLayers, ChannelTransformOfOneChannelIsThePerValueTransform) {
  const std::vector<float> mean{0.3f, -1.1f}, var{0.7f, 2.9f}, gamma{1.02f, 0.97f}, beta{-0.05f, 0.4f}, bias{0.25f, -0.6f};
  const auto values = testing::random_values(64, 11, -3.f, 3.f);
  for (bool batch_norm : {false, true})
    for (bool with_bias : {false, true})
      for (PointwiseOp op : {PointwiseOp::identity, PointwiseOp::relu, PointwiseOp::leaky_relu, PointwiseOp::tanh}) {
        ChannelTransform t;
        if (batch_norm) t.mean = mean.data(), t.var = var.data(), t.gamma = gamma.data(), t.beta = beta.data(), t.eps = 1e-5f;
        if (with_bias) t.bias = bias.data();
        t = t.with_op(op, 0.2f);
        for (int c = 0; c < 2; ++c)
          for (float v : values)
            ASSERT_EQ(t.channel(c)(v), t(c, v)) << "BatchNorm " << batch_norm << ", bias " << with_bias << ", op "
                                                 << int(op) << ", channel " << c << ", value " << v;
      }
}

TEST(nnLayers, CropAndPadRoundTripTheActuatorMap) {
  auto ctx = strehl::testing::cpu_context();
  auto map = testing::random_values(2 * 40 * 40, 3);
  ZeroPad2d pad = ZeroPad2d::centred(12, 40, 40);
  Crop2d crop({12, 12, 40, 40});
  ConstTensor framed = pad.forward(*ctx, {map.data(), {2, 1, 40, 40}});
  ASSERT_EQ(framed.dims, (Dims{2, 1, 64, 64}));
  EXPECT_EQ(framed.data[0], 0.f);
  EXPECT_EQ(framed.data[12 * 64 + 12], map[0]);
  ConstTensor back = crop.forward(*ctx, framed);
  EXPECT_EQ(std::vector<float>(back.data, back.data + back.dims.count()), map);
}

TEST(nnLayers, WrongShapesThrowNamingTheProblem) {
  auto ctx = strehl::testing::cpu_context();
  ParameterSlab slab;
  Conv2d conv(slab, "down.0.conv", {4, 8, 4, 2, 1, false});
  BatchNorm2d bn(slab, "down.1.bn", 8);
  slab.allocate(*ctx);
  std::vector<float> x(3 * 16 * 16);
  try {
    conv.forward(*ctx, {x.data(), {1, 3, 16, 16}});
    FAIL() << "a 3-channel input to a 4-channel conv was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("down.0.conv.weight"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("(1 x 3 x 16 x 16)"), std::string::npos) << e.what();
  }
  EXPECT_THROW(bn.forward(*ctx, {x.data(), {1, 3, 16, 16}}), Error);
  EXPECT_THROW(bn.forward(*ctx, {x.data(), {1, 8, 1, 1}}), Error);  // one value per channel in training
  ChannelConcat concat;
  EXPECT_THROW(concat.forward(*ctx, {x.data(), {1, 1, 4, 4}}, {x.data(), {1, 1, 4, 5}}), Error);
  Crop2d crop({0, 0, 20, 20});
  EXPECT_THROW(crop.forward(*ctx, {x.data(), {1, 3, 16, 16}}), Error);
  EXPECT_THROW(Conv2d(slab, "late", {1, 1, 3}), Error);  // registered after allocate
}

}  // namespace
}  // namespace strehl::nn
