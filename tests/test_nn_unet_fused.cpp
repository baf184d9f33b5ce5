// The U-Net's fused inference forward (UNetConfig::fused): the same bits as the layer-by-layer eval
// forward on the CPU, in fp32 and bf16, at batch 1 and 2, with BatchNorm statistics away from their
// initial values; backward after it is refused. On the GPU: fused equals layer-by-layer (the plain
// GEMM and the streamed formulations) and follows the CPU (GPU cases skip without a GPU).
#include "tests/nn_cases.h"
#include "tests/test_inputs.h"

namespace strehl::nn {
namespace {

using strehl::testing::relative_l2;

struct FusedCase {
  bool fused = true, bf16 = false, streamed = false;
  int batch = 1;
};

// The eval output for one case, BatchNorm statistics away from their initial values
// (testing::unet_eval_output); checks that the forward was the fused one exactly when asked.
std::vector<float> eval_output(const Context& ctx, const FusedCase& c) {
  UNetConfig config;
  config.base_width = 8;
  config.gemm = true;
  config.fused = c.fused, config.bf16 = c.bf16, config.streamed = c.streamed;
  const Dims input{c.batch, 4, 64, 64};
  bool fused = !c.fused;
  const auto out = testing::unet_eval_output(ctx, config, input, testing::random_values(input.count(), 12, 0.f, 1.f), true, &fused);
  EXPECT_EQ(fused, c.fused);
  return out;
}

TEST(nnUNetFused, SameBitsAsTheLayerByLayerForwardOnTheCpu) {
  auto cpu = strehl::testing::cpu_context();
  for (bool bf16 : {false, true})
    for (int batch : {1, 2}) {
      const auto fused = eval_output(*cpu, {true, bf16, false, batch});
      const auto layered = eval_output(*cpu, {false, bf16, false, batch});
      ASSERT_EQ(fused.size(), layered.size());
      EXPECT_EQ(fused, layered) << (bf16 ? "bf16" : "fp32") << ", batch " << batch;
      EXPECT_GT(relative_l2(fused, std::vector<float>(fused.size(), 0.f)), 0.1) << "a non-trivial output";
    }
}

// A width-4 U-Net on the gemm formulation in eval mode, its parameters in `slab` (initialised, seed 3).
std::unique_ptr<UNet> narrow_eval_net(const Context& ctx, ParameterSlab& slab, bool fused = true) {
  UNetConfig config;
  config.base_width = 4;
  config.gemm = true;
  config.fused = fused;
  auto net = std::make_unique<UNet>(slab, config);
  slab.allocate(ctx);
  slab.initialise(3);
  net->set_training(false);
  return net;
}

TEST(nnUNetFused, BackwardAfterTheFusedForwardIsRefused) {
  auto cpu = strehl::testing::cpu_context();
  ParameterSlab slab;
  const auto net = narrow_eval_net(*cpu, slab);
  Buffer<float> x(*cpu, {4 * 64 * 64}), dy(*cpu, {64 * 64});
  cpu->fill_zero(x.data(), x.bytes());
  net->forward(*cpu, {x.data(), {1, 4, 64, 64}});
  EXPECT_THROW(net->backward(*cpu, {dy.data(), {1, 1, 64, 64}}), Error);
}

// forward()'s midway (the point where UNetReconstructor starts the linear reconstruction beside the U-Net) is called
// once a forward, fused or layer by layer, and changes nothing in the output.
TEST(nnUNetFused, MidwayIsCalledOnceAndChangesNothing) {
  auto cpu = strehl::testing::cpu_context();
  for (bool fused : {true, false}) {
    ParameterSlab slab;
    const auto net = narrow_eval_net(*cpu, slab, fused);
    const auto input = testing::random_values(4 * 64 * 64, 12, 0.f, 1.f);
    const auto x = Buffer<float>::from_host(*cpu, {4 * 64 * 64}, input);
    ConstTensor plain = net->forward(*cpu, {x.data(), {1, 4, 64, 64}});
    const auto without = strehl::testing::download(*cpu, plain.data, 64 * 64);
    int calls = 0;
    ConstTensor hooked = net->forward(*cpu, {x.data(), {1, 4, 64, 64}}, [&] { ++calls; });
    EXPECT_EQ(calls, 1) << (fused ? "fused" : "layer by layer");
    EXPECT_EQ(strehl::testing::download(*cpu, hooked.data, 64 * 64), without) << (fused ? "fused" : "layer by layer");
  }
}

TEST(nnUNetFusedGpu, FusedEqualsLayerByLayerAndFollowsTheCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  for (bool streamed : {false, true})
    for (bool bf16 : {false, true}) {
      const std::string name = std::string(streamed ? "streamed" : "gemm") + (bf16 ? ", bf16" : ", fp32");
      const auto fused = eval_output(*gpu, {true, bf16, streamed, 1});
      EXPECT_LT(relative_l2(fused, eval_output(*gpu, {false, bf16, streamed, 1})), 1e-6) << name;
      EXPECT_LT(relative_l2(fused, eval_output(*cpu, {true, bf16, false, 1})), testing::kLayerParity) << name;
    }
}

}  // namespace
}  // namespace strehl::nn
