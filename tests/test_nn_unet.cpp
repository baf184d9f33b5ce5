// The pix2pix U-Net on the CPU: shapes and key names of the paper network, its backward against finite
// differences on a small instance, and that a narrow one overfits 64 samples.
#include <chrono>
#include <cmath>

#include "nn/crop_pad.h"
#include "nn/loss.h"
#include "tests/nn_cases.h"

namespace strehl::nn {
namespace {

TEST(nnUNet, PaperNetworkShapesAndKeys) {
  ParameterSlab slab;
  UNet net(slab, UNetConfig{});
  // Convolutions 4-64-128-256-512-512-512 down, no bias before a BatchNorm; BN on down 1..4, up 1..5.
  EXPECT_EQ(slab.tensor(slab.find("down.0.conv.weight")).shape, (Shape{64, 4, 4, 4}));
  EXPECT_EQ(slab.tensor(slab.find("down.5.conv.weight")).shape, (Shape{512, 512, 4, 4}));
  EXPECT_EQ(slab.tensor(slab.find("up.5.conv.weight")).shape, (Shape{512, 512, 4, 4}));
  EXPECT_EQ(slab.tensor(slab.find("up.4.conv.weight")).shape, (Shape{1024, 512, 4, 4}));
  EXPECT_EQ(slab.tensor(slab.find("up.0.conv.weight")).shape, (Shape{128, 1, 4, 4}));
  EXPECT_EQ(slab.tensor(slab.find("up.0.conv.bias")).shape, (Shape{1}));
  EXPECT_LT(slab.find("down.0.bn.weight"), 0);
  EXPECT_LT(slab.find("down.5.bn.weight"), 0);
  EXPECT_LT(slab.find("up.0.bn.weight"), 0);
  EXPECT_LT(slab.find("down.1.conv.bias"), 0);
  EXPECT_GE(slab.find("down.4.bn.running_var"), 0);
  EXPECT_GE(slab.find("up.5.bn.running_mean"), 0);
  // Trained parameters of pix2pix's UnetGenerator(4, 1, 6, ngf=64): down convs 16 (4*64 + 64*128 +
  // 128*256 + 256*512 + 2*512*512) = 11,145,216; up convs 16 (512*512 + 1024*512 + 1024*256 + 512*128 +
  // 256*64 + 128*1) + 1 = 18,089,985; BN affine 2 (128+256+512+512) + 2 (64+128+256+512+512) = 5,760.
  int64_t count = 0;
  for (const SlabTensor& t : slab.tensors())
    if (t.trainable) count += t.shape.count();
  EXPECT_EQ(count, 29240961);
}

TEST(nnUNet, BackwardMatchesFiniteDifferences) {
  UNetConfig config;
  config.in_channels = 2;
  config.base_width = 2;
  config.levels = 3;
  testing::LayerFactory factory = [config](ParameterSlab& slab) -> std::unique_ptr<testing::LayerUnderTest> {
    return std::make_unique<testing::UNetUnderTest>(slab, config);
  };
  const Dims input{3, 2, 8, 8};
  auto e = testing::check_gradients(factory, input, testing::random_values(input.count(), 4), 2e-3f, 11, 40);
  EXPECT_LT(e.parameters, testing::kFiniteDifference) << e.worst;
}

TEST(nnUNet, NarrowNetworkOverfits64Samples) {
  // Inputs in [0, 1] (normalised camera crops); the target, a local function of the input on the
  // central 40 x 40 (the actuator map in its 64 x 64 frame), the SPEC's L1-relative loss and Adam.
  auto ctx = strehl::testing::cpu_context();
  const int samples = 64, batch = 16, epochs = 45;
  UNetConfig config;
  config.base_width = 8;
  ParameterSlab slab;
  UNet net(slab, config);
  slab.allocate(*ctx);
  slab.initialise(1);
  const Dims one{1, 4, 64, 64};
  auto inputs = testing::random_values(samples * one.count(), 2, 0.f, 1.f);
  std::vector<float> targets(size_t(samples) * 64 * 64, 0.f), mask(64 * 64, 0.f);
  for (int s = 0; s < samples; ++s)
    for (int r = 12; r < 52; ++r)
      for (int c = 12; c < 52; ++c) {
        const float* x = inputs.data() + s * one.count() + r * 64 + c;
        targets[(s * 64 + r) * 64 + c] = 0.5f * (x[0] - x[4096]) + 0.25f * (x[2 * 4096] - x[3 * 4096]);
        mask[r * 64 + c] = 1.f;
      }
  AdamConfig adam;
  adam.learning_rate = 5e-3;
  std::vector<float> grad(size_t(batch) * 64 * 64);
  const auto start = std::chrono::steady_clock::now();
  double first = 0, last = 0;
  int64_t step = 0;
  for (int epoch = 0; epoch < epochs; ++epoch) {
    double epoch_loss = 0;
    for (int b = 0; b < samples / batch; ++b) {
      ConstTensor x{inputs.data() + b * batch * one.count(), {batch, 4, 64, 64}};
      ConstTensor y{targets.data() + b * batch * 4096, {batch, 1, 64, 64}};
      ConstTensor out = net.forward(*ctx, x);
      float loss = 0;
      l1_relative_loss(*ctx, out, y, mask.data(), &loss, grad.data());
      slab.zero_grad();
      net.backward(*ctx, {grad.data(), out.dims});
      slab.adam_step(adam, ++step);
      epoch_loss += loss / (samples / batch);
    }
    if (epoch == 0) first = epoch_loss;
    last = epoch_loss;
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("U-Net width 8: L1-relative loss %.1f -> %.1f in %d epochs, %.1f s\n", first, last, epochs, seconds);
  EXPECT_LT(last, first / 10);
  // No assertion on the time: speed is a benchmark's business (the test is sized for < 1 min on 2 cores).
}

}  // namespace
}  // namespace strehl::nn
