// nn/ on the GPU against the CPU oracle: every layer case forward and backward, the U-Net, the
// initialisers, the losses and Adam (relative L2 under 1e-4 in fp32). Skipped without a GPU.
#include "nn/loss.h"
#include "tests/nn_cases.h"

namespace strehl::nn {
namespace {

using strehl::testing::relative_l2;
using testing::kLayerParity;

void expect_runs_agree(const testing::LayerRun& gpu, const testing::LayerRun& cpu, const std::string& name) {
  EXPECT_LT(relative_l2(gpu.output, cpu.output), kLayerParity) << name << ": output";
  EXPECT_LT(relative_l2(gpu.input_grad, cpu.input_grad), kLayerParity) << name << ": input gradient";
  EXPECT_LT(relative_l2(gpu.parameter_grads, cpu.parameter_grads), kLayerParity) << name << ": parameter gradients";
  EXPECT_LT(relative_l2(gpu.states, cpu.states), kLayerParity) << name << ": running statistics";
  EXPECT_LT(relative_l2(gpu.values, cpu.values), 1e-6) << name << ": initial values";
}

TEST(nnParity, EveryLayerForwardAndBackward) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  for (const auto& c : testing::layer_cases()) {
    auto x = testing::case_input(c);
    // The output shape comes from a CPU forward; the gradient is random.
    auto reference = testing::run_layer(*cpu, c.factory, c.input, x, {});
    auto dy = testing::random_values(int64_t(reference.output.size()), 17);
    auto on_cpu = testing::run_layer(*cpu, c.factory, c.input, x, dy, 2);
    auto on_gpu = testing::run_layer(*gpu, c.factory, c.input, x, dy, 2);
    expect_runs_agree(on_gpu, on_cpu, c.name);
  }
}

TEST(nnParity, ConvBackwardCanSkipTheParameterGradientsOnTheGpu) {
  STREHL_GPU_OR_SKIP(gpu);
  testing::expect_conv_skips_parameter_gradients(*gpu);
}

TEST(nnParity, UNetTrainingAndEvalPasses) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  UNetConfig config;
  config.base_width = 8;
  const Dims input{4, 4, 64, 64};
  // Training on cuDNN, training on im2col + cuBLAS GEMMs (unet.conv: gemm), then the eval pass with
  // GEMM forwards (control.unet_conv: gemm), layer by layer: backward needs its tensors (the fused
  // forward's cases: test_nn_unet_fused.cpp).
  for (const auto& [training, gemm] : {std::pair{true, false}, {true, true}, {false, true}}) {
    config.gemm = gemm, config.fused = training;
    testing::LayerFactory factory = [config, training](ParameterSlab& slab) -> std::unique_ptr<testing::LayerUnderTest> {
      auto net = std::make_unique<testing::UNetUnderTest>(slab, config);
      net->net.set_training(training);
      return net;
    };
    auto x = testing::random_values(input.count(), 5, 0.f, 1.f);
    auto dy = testing::random_values(input.count() / 4, 6);
    auto on_cpu = testing::run_layer(*cpu, factory, input, x, dy);
    auto on_gpu = testing::run_layer(*gpu, factory, input, x, dy);
    expect_runs_agree(on_gpu, on_cpu, std::string(training ? "U-Net train" : "U-Net eval") + (gemm ? ", gemm" : ", cuDNN"));
  }
}

// The GEMM formulation on TF32 tensor cores (Conv2dConfig::gemm with tf32: unet.conv gemm, unet.math
// tf32): a convolution and a transposed convolution of U-Net shape at a training batch, forward and
// backward, within TF32's rounding (10-bit mantissas: 5e-3 relative) of the CPU's fp32, and further
// from the GPU's strict-fp32 GEMMs than fp32 sums in another order are (1e-5): TF32 did run.
TEST(nnParity, Tf32GemmLayersFollowTheCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  auto layer = [](bool transposed, bool tf32) -> testing::LayerFactory {
    Conv2dConfig c{transposed ? 16 : 32, transposed ? 8 : 16, 4, 2, 1, transposed, UNet::conv_init()};
    c.gemm = true, c.tf32 = tf32;
    return [c, transposed](ParameterSlab& slab) -> std::unique_ptr<testing::LayerUnderTest> {
      if (transposed) return std::make_unique<testing::Adapted<ConvTranspose2d>>(slab, "deconv", c);
      return std::make_unique<testing::Adapted<Conv2d>>(slab, "conv", c);
    };
  };
  for (bool transposed : {false, true}) {
    const std::string name = transposed ? "deconv" : "conv";
    const Dims input = transposed ? Dims{8, 16, 8, 8} : Dims{8, 32, 16, 16};
    const testing::LayerFactory tf32 = layer(transposed, true), strict = layer(transposed, false);
    auto x = testing::random_values(input.count(), 3);
    auto dy = testing::random_values(testing::run_layer(*cpu, tf32, input, x, {}).output.size(), 4);
    auto on_cpu = testing::run_layer(*cpu, tf32, input, x, dy), on_gpu = testing::run_layer(*gpu, tf32, input, x, dy);
    EXPECT_LT(relative_l2(on_gpu.output, on_cpu.output), 5e-3) << name;
    EXPECT_LT(relative_l2(on_gpu.input_grad, on_cpu.input_grad), 5e-3) << name;
    EXPECT_LT(relative_l2(on_gpu.parameter_grads, on_cpu.parameter_grads), 5e-3) << name;
    auto fp32 = testing::run_layer(*gpu, strict, input, x, dy);
    EXPECT_LT(relative_l2(fp32.output, on_cpu.output), kLayerParity) << name << ": strict fp32";
    EXPECT_GT(relative_l2(on_gpu.output, fp32.output), 1e-5) << name << ": the TF32 output is the strict one";
  }
}

// Every cuDNN algorithm chosen is deterministic, and so are cuBLAS's GEMMs (unet.conv: gemm): two
// training passes of the same U-Net on the same data give the same bits (outputs, every gradient,
// running statistics).
TEST(nnParity, GpuTrainingPassIsBitwiseRepeatable) {
  STREHL_GPU_OR_SKIP(gpu);
  UNetConfig config;
  config.base_width = 8;
  const Dims input{8, 4, 64, 64};
  for (bool gemm : {false, true}) {
    config.gemm = gemm;
    testing::LayerFactory factory = [config](ParameterSlab& slab) -> std::unique_ptr<testing::LayerUnderTest> {
      return std::make_unique<testing::UNetUnderTest>(slab, config);
    };
    auto x = testing::random_values(input.count(), 7, 0.f, 1.f);
    auto dy = testing::random_values(input.count() / 4, 8);
    auto first = testing::run_layer(*gpu, factory, input, x, dy), second = testing::run_layer(*gpu, factory, input, x, dy);
    SCOPED_TRACE(gemm ? "gemm" : "cuDNN");
    EXPECT_EQ(first.output, second.output);
    EXPECT_EQ(first.input_grad, second.input_grad);
    EXPECT_EQ(first.parameter_grads, second.parameter_grads);
    EXPECT_EQ(first.states, second.states);
  }
}

// The bf16 GEMM forwards (control.unet_math: bf16) on the GPU against the CPU's: both are fp32 sums of
// the same bf16 products, so they agree to fp32 rounding. The U-Net in eval mode, batch 1 and 3.
TEST(nnParity, Bf16UNetEvalFollowsTheCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  UNetConfig config;
  config.base_width = 8;
  config.gemm = config.bf16 = true;
  for (int n : {1, 3}) {
    const Dims input{n, 4, 64, 64};
    auto x = testing::random_values(input.count(), 10 + n, 0.f, 1.f);
    EXPECT_LT(relative_l2(testing::unet_eval_output(*gpu, config, input, x), testing::unet_eval_output(*cpu, config, input, x)),
              kLayerParity)
        << "batch " << n;
  }
}

std::vector<float> loss_and_gradient(const Context& ctx, bool relative, const std::vector<float>& p,
                                     const std::vector<float>& y, const std::vector<float>& mask, Dims d) {
  auto bp = Buffer<float>::from_host(ctx, {d.count()}, p), by = Buffer<float>::from_host(ctx, {d.count()}, y);
  auto bm = Buffer<float>::from_host(ctx, {d.plane()}, mask);
  Buffer<float> grad(ctx, {d.count()}), loss(ctx, {1});
  if (relative) l1_relative_loss(ctx, {bp.data(), d}, {by.data(), d}, bm.data(), loss.data(), grad.data());
  else mse_loss(ctx, {bp.data(), d}, {by.data(), d}, loss.data(), grad.data());
  auto out = grad.download();
  out.push_back(loss.download()[0]);
  return out;
}

TEST(nnParity, LossesAndAdam) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  const Dims d{8, 1, 64, 64};
  auto p = testing::random_values(d.count(), 1), y = testing::random_values(d.count(), 2);
  std::vector<float> mask(size_t(d.plane()), 0.f);
  for (int r = 12; r < 52; ++r)
    for (int c = 12; c < 52; ++c) mask[r * 64 + c] = 1.f;
  for (bool relative : {false, true})
    EXPECT_LT(relative_l2(loss_and_gradient(*gpu, relative, p, y, mask, d), loss_and_gradient(*cpu, relative, p, y, mask, d)),
              kLayerParity)
        << (relative ? "L1-relative" : "MSE");

  auto adam_values = [](const Context& ctx) {
    ParameterSlab slab;
    slab.add_parameter("w", {1000}, Initialiser::normal(0.f, 1.f));
    slab.allocate(ctx);
    slab.initialise(8);
    auto g = testing::random_values(1000, 9);
    for (int t = 1; t <= 3; ++t) {
      ctx.copy_to_device(slab.grads(), g.data(), g.size() * sizeof(float));
      slab.adam_step(AdamConfig{}, t);
    }
    std::vector<float> out(1000);
    ctx.copy_to_host(out.data(), slab.values(), out.size() * sizeof(float));
    return out;
  };
  EXPECT_LT(relative_l2(adam_values(*gpu), adam_values(*cpu)), 1e-6);
}

}  // namespace
}  // namespace strehl::nn
