// The layer cases of the consistency harness: each a factory, an input shape and input values. The
// finite-difference test and the CPU-vs-GPU parity test run the same list.
#pragma once
#include <string>
#include <vector>

#include "nn/batch_norm2d.h"
#include "nn/concat.h"
#include "nn/conv2d.h"
#include "nn/conv_transpose2d.h"
#include "nn/crop_pad.h"
#include "nn/elementwise.h"
#include "nn/unet.h"
#include "tests/nn_harness.h"

namespace strehl::nn::testing {

// Channel concat of the input's first `split` channels with the rest (batch 1: both are contiguous).
struct SplitConcat : LayerUnderTest {
  explicit SplitConcat(int split) : split_(split) {}
  ConstTensor forward(const Context& ctx, ConstTensor x) override {
    Dims a{1, split_, x.dims.h, x.dims.w}, b{1, x.dims.c - split_, x.dims.h, x.dims.w};
    return concat_.forward(ctx, {x.data, a}, {x.data + a.count(), b});
  }
  ConstTensor backward(const Context& ctx, ConstTensor x, ConstTensor dy) override {
    auto [da, db] = concat_.backward(ctx, dy);
    Tensor dx = grad_.resize(ctx, x.dims);
    ctx.copy_on_device(dx.data, da.data, da.dims.count() * sizeof(float));
    ctx.copy_on_device(dx.data + da.dims.count(), db.data, db.dims.count() * sizeof(float));
    return dx;
  }
  int split_;
  ChannelConcat concat_;
  TensorStorage grad_;
};

// BatchNorm2d in eval mode with running statistics moved away from (0, 1) by a few training passes.
struct EvalBatchNorm : LayerUnderTest {
  EvalBatchNorm(ParameterSlab& slab, int channels) : bn(slab, "bn", channels, Initialiser::normal(1.f, 0.3f)) {}
  ConstTensor forward(const Context& ctx, ConstTensor x) override {
    for (; warmups_ < 3; ++warmups_) {  // all on the first call: finite differences see fixed statistics
      bn.set_training(true);
      bn.forward(ctx, x);
    }
    bn.set_training(false);
    return bn.forward(ctx, x);
  }
  ConstTensor backward(const Context& ctx, ConstTensor x, ConstTensor dy) override { return bn.backward(ctx, x, dy); }
  BatchNorm2d bn;
  int warmups_ = 0;
};

// The whole U-Net as one layer (it produces no input gradient: its input is data).
struct UNetUnderTest : LayerUnderTest {
  UNetUnderTest(ParameterSlab& slab, const UNetConfig& config) : net(slab, config) {}
  ConstTensor forward(const Context& ctx, ConstTensor x) override { return net.forward(ctx, x); }
  ConstTensor backward(const Context& ctx, ConstTensor, ConstTensor dy) override {
    net.backward(ctx, dy);
    return {};
  }
  UNet net;
};

// The U-Net's eval-mode output on ctx for x (input), weights of seed 9, prepared for inference (the
// bf16 and streamed formulations' weight copies). With random_statistics the BatchNorms' running
// statistics are set to random values (mean in [-0.3, 0.3], var in [0.5, 2]) so that each shifts and
// scales. `fused`, when given, receives whether the forward was the fused one (UNet::fused_inference);
// `implicit_levels` the levels it ran by the implicit kernel (UNet::implicit_levels).
inline std::vector<float> unet_eval_output(const Context& ctx, const UNetConfig& config, Dims input, const std::vector<float>& x,
                                           bool random_statistics = false, bool* fused = nullptr,
                                           std::string* implicit_levels = nullptr) {
  ParameterSlab slab;
  UNet net(slab, config);
  slab.allocate(ctx);
  slab.initialise(9);
  int seed = 100;
  for (const SlabTensor& t : slab.tensors()) {
    const bool mean = t.name.find("running_mean") != std::string::npos, var = t.name.find("running_var") != std::string::npos;
    if (!random_statistics || (!mean && !var)) continue;
    const auto v = mean ? random_values(t.shape.count(), ++seed, -0.3f, 0.3f) : random_values(t.shape.count(), ++seed, 0.5f, 2.f);
    ctx.copy_to_device(slab.value(slab.find(t.name)), v.data(), v.size() * sizeof(float));
  }
  net.set_training(false);
  net.prepare_inference(ctx, input.n == 1 ? input.h : 0);
  if (fused) *fused = net.fused_inference();
  auto bx = Buffer<float>::from_host(ctx, {input.count()}, x);
  ConstTensor y = net.forward(ctx, {bx.data(), input});
  if (implicit_levels) *implicit_levels = net.implicit_levels();
  std::vector<float> out(size_t(y.dims.count()));
  ctx.copy_to_host(out.data(), y.data, out.size() * sizeof(float));
  return out;
}

struct LayerCase {
  std::string name;
  LayerFactory factory;
  Dims input;
  bool away_from_zero = false;  // inputs with |x| >= 0.2 (kinks)
  float eps = 1e-2f;            // finite-difference step
};

inline std::vector<LayerCase> layer_cases() {
  auto conv = [](Conv2dConfig c) {
    return [c](ParameterSlab& s) -> std::unique_ptr<LayerUnderTest> {
      Conv2dConfig cfg = c;
      cfg.bias_init = Initialiser::normal(0.f, 0.5f);
      return std::make_unique<Adapted<Conv2d>>(s, "conv", cfg);
    };
  };
  auto transposed = [](Conv2dConfig c) {
    return [c](ParameterSlab& s) -> std::unique_ptr<LayerUnderTest> {
      Conv2dConfig cfg = c;
      cfg.bias_init = Initialiser::normal(0.f, 0.5f);
      return std::make_unique<Adapted<ConvTranspose2d>>(s, "deconv", cfg);
    };
  };
  auto with_gemm = [](Conv2dConfig c) {
    c.gemm = true;
    return c;
  };
  auto small_batch = [](Conv2dConfig c) {
    c.small_batch_gemm = true;
    return c;
  };
  auto activation = [](ActivationKind kind, float slope = 0.f) {
    return [kind, slope](ParameterSlab&) -> std::unique_ptr<LayerUnderTest> {
      return std::make_unique<Adapted<ElementwiseActivation>>(kind, slope);
    };
  };
  return {
      {"conv3x3_stride1_pad1_bias", conv({3, 4, 3, 1, 1, true}), {2, 3, 6, 5}},
      {"conv4x4_stride2_pad1", conv({2, 3, 4, 2, 1, false}), {2, 2, 8, 8}},
      {"conv2x2_stride3_pad0_bias", conv({3, 2, 2, 3, 0, true}), {3, 3, 7, 8}},
      // one output channel at stride 1: the GPU's batched-GEMM tap formulation (the SAC heads)
      {"conv3x3_to_one_channel_bias", conv({5, 1, 3, 1, 1, true}), {3, 5, 6, 7}},
      {"conv2x2_to_one_channel_pad0", conv({3, 1, 2, 1, 0, false}), {2, 3, 5, 4}},
      // the SAC first stages' shape class (a few inputs, 8k outputs, width 4k): with STREHL_THIN_CONV=1 the
      // GPU's thin kernels (nn/thin_convolution.h), cuDNN otherwise
      {"conv3x3_bias_relu_thin_shape",
       conv({5, 8, 3, 1, 1, true, Initialiser::xavier_uniform(), Initialiser::normal(0.f, 0.1f), false, true}),
       {3, 5, 7, 8}, false, 1e-3f},
      // channels-last (NHWC) activations: cuDNN's NHWC kernels on the GPU, NCHW between copies on the CPU
      {"conv3x3_bias_relu_channels_last",
       conv({3, 4, 3, 1, 1, true, Initialiser::xavier_uniform(), Initialiser::zeros(), false, true, false, true}),
       {2, 3, 4, 4}, false, 1e-3f},
      {"conv4x4_stride2_channels_last",
       conv({2, 3, 4, 2, 1, true, Initialiser::xavier_uniform(), Initialiser::zeros(), false, false, false, true}),
       {2, 2, 8, 8}},
      {"conv3x3_to_one_channel_channels_last",
       conv({5, 1, 3, 1, 1, true, Initialiser::xavier_uniform(), Initialiser::zeros(), false, false, false, true}),
       {3, 5, 6, 7}},
      // 4 x a power of two channels: the GPU's shuffle kernel for the taps product (the SAC heads)
      {"conv3x3_to_one_channel_channels_last_8",
       conv({8, 1, 3, 1, 1, true, Initialiser::xavier_uniform(), Initialiser::zeros(), false, false, false, true}),
       {3, 8, 5, 6}},
      {"conv2x2_to_one_channel_channels_last_64",
       conv({64, 1, 2, 1, 0, false, Initialiser::xavier_uniform(), Initialiser::zeros(), false, false, false, true}),
       {2, 64, 4, 3}},
      // the SAC trunks' fused bias + ReLU (4 x 4 planes: the four-wide pass)
      {"conv3x3_bias_relu_fused", conv({3, 4, 3, 1, 1, true, Initialiser::xavier_uniform(), Initialiser::zeros(), false, true}),
       {2, 3, 4, 4}, false, 1e-3f},
      // batches of at most 4: the GPU's direct kernel forward (the SAC policy acting), both layouts
      {"conv3x3_bias_relu_small_batch",
       conv(small_batch({5, 6, 3, 1, 1, true, Initialiser::xavier_uniform(), Initialiser::zeros(), false, true})),
       {2, 5, 6, 7}, false, 1e-3f},
      {"conv3x3_bias_relu_small_batch_channels_last",
       conv(small_batch({5, 6, 3, 1, 1, true, Initialiser::xavier_uniform(), Initialiser::zeros(), false, true, false,
                         true})),
       {1, 5, 6, 7}, false, 1e-3f},
      {"conv4x4_stride2_small_batch", conv(small_batch({3, 5, 4, 2, 1, true})), {3, 3, 8, 8}},
      {"deconv4x4_stride2_pad1_bias", transposed({3, 2, 4, 2, 1, true}), {2, 3, 4, 4}},
      // im2col + cuBLAS GEMM forwards on the GPU (Conv2dConfig::gemm; the loop's batch-1 U-Net), batch 1 and more
      {"conv4x4_stride2_gemm_batch1", conv(with_gemm({3, 4, 4, 2, 1, false})), {1, 3, 8, 8}},
      {"conv3x3_bias_gemm", conv(with_gemm({3, 2, 3, 1, 1, true})), {2, 3, 5, 6}},
      {"deconv4x4_stride2_gemm_batch1", transposed(with_gemm({4, 3, 4, 2, 1, true})), {1, 4, 2, 2}},
      {"deconv4x4_stride2_gemm", transposed(with_gemm({3, 2, 4, 2, 1, false})), {3, 3, 4, 4}},
      {"deconv3x3_stride1_pad0", transposed({2, 3, 3, 1, 0, false}), {2, 2, 3, 4}},
      {"deconv4x4_stride2_pad1_to_1x1", transposed({4, 3, 4, 2, 1, false}), {3, 4, 1, 1}},
      {"batch_norm_train",
       [](ParameterSlab& s) -> std::unique_ptr<LayerUnderTest> {
         return std::make_unique<Adapted<BatchNorm2d>>(s, "bn", 3, Initialiser::normal(1.f, 0.3f));
       },
       {4, 3, 3, 3}, false, 5e-3f},
      {"batch_norm_eval", [](ParameterSlab& s) -> std::unique_ptr<LayerUnderTest> { return std::make_unique<EvalBatchNorm>(s, 3); },
       {4, 3, 3, 3}},
      {"relu", activation(ActivationKind::relu), {2, 3, 4, 4}, true},
      {"leaky_relu", activation(ActivationKind::leaky_relu, 0.2f), {2, 3, 4, 4}, true},
      {"tanh", activation(ActivationKind::tanh), {2, 3, 4, 4}, false, 5e-3f},
      {"concat", [](ParameterSlab&) -> std::unique_ptr<LayerUnderTest> { return std::make_unique<SplitConcat>(2); },
       {1, 5, 3, 4}},
      {"crop",
       [](ParameterSlab&) -> std::unique_ptr<LayerUnderTest> {
         return std::make_unique<Adapted<Crop2d>>(Window{2, 1, 4, 5});
       },
       {2, 2, 8, 8}},
      {"pad",
       [](ParameterSlab&) -> std::unique_ptr<LayerUnderTest> {
         return std::make_unique<Adapted<ZeroPad2d>>(ZeroPad2d::centred(3, 4, 5));
       },
       {2, 2, 4, 5}},
  };
}

inline std::vector<float> case_input(const LayerCase& c, uint32_t seed = 3) {
  return c.away_from_zero ? values_away_from_zero(c.input.count(), seed) : random_values(c.input.count(), seed);
}

// Conv2d::backward with ParamGrad::skip on `ctx`: the same input gradient as with the parameter
// gradients, which stay untouched (the SAC actor step back-propagates through the critics this way).
inline void expect_conv_skips_parameter_gradients(const Context& ctx) {
  ParameterSlab slab;
  Conv2d conv(slab, "conv", {3, 4, 3, 1, 1, true, Initialiser::normal(0.f, 1.f), Initialiser::constant(0.1f)});
  slab.allocate(ctx);
  slab.initialise(5);
  const Dims xd{2, 3, 6, 6}, yd{2, 4, 6, 6};
  auto x = Buffer<float>::from_host(ctx, {xd.count()}, random_values(xd.count(), 8));
  auto dy = Buffer<float>::from_host(ctx, {yd.count()}, random_values(yd.count(), 9));
  auto host = [&](const float* p, int64_t n) {
    std::vector<float> h(static_cast<size_t>(n));
    ctx.copy_to_host(h.data(), p, h.size() * sizeof(float));
    return h;
  };
  conv.forward(ctx, {x.data(), xd});
  slab.zero_grad();
  const std::vector<float> with = host(conv.backward(ctx, {x.data(), xd}, {dy.data(), yd}).data, xd.count());
  const std::vector<float> grads = host(slab.grads(), slab.parameter_count());
  slab.zero_grad();
  const std::vector<float> without =
      host(conv.backward(ctx, {x.data(), xd}, {dy.data(), yd}, InputGrad::compute, ParamGrad::skip).data, xd.count());
  EXPECT_EQ(with, without) << "the input gradient must not depend on skipping the parameter gradients";
  for (float g : host(slab.grads(), slab.parameter_count())) ASSERT_EQ(g, 0.f) << "a skipped parameter gradient was written";
  double norm = 0;
  for (float g : grads) norm += double(g) * g;
  EXPECT_GT(norm, 0.0) << "the accumulated gradients were all zero: the check above proves nothing";
}

}  // namespace strehl::nn::testing
