// The bf16 U-Net path (control.unet_math: bf16) on the CPU: bfloat16 rounding to nearest even, and
// the GEMM-formulation convolutions with Conv2dConfig::bf16 computing exactly the fp32 convolution of
// bf16-rounded weights and inputs (and so differing from unrounded fp32 by bf16's precision). The GPU
// follows the CPU in test_nn_parity.cpp.
#include "kernels/bfloat16.h"
#include "rl/unet_reconstructor.h"
#include "tests/nn_cases.h"

namespace strehl::nn {
namespace {

using strehl::testing::relative_l2;

TEST(nnBfloat16, RoundsToNearestEven) {
  EXPECT_EQ(to_bfloat16(1.f), 0x3f80);
  EXPECT_EQ(to_bfloat16(-2.f), 0xc000);
  // 1 + 2^-8 lies halfway between 1 (even) and 1 + 2^-7: to 1. 1 + 3 x 2^-8 lies halfway between
  // 1 + 2^-7 (odd) and 1 + 2^-6 (even): up.
  EXPECT_EQ(to_bfloat16(1.f + 0x1p-8f), 0x3f80);
  EXPECT_EQ(to_bfloat16(1.f + 3 * 0x1p-8f), 0x3f82);
  EXPECT_EQ(to_bfloat16(1.f + 0x1p-8f + 0x1p-20f), 0x3f81);  // just above halfway: up
  EXPECT_EQ(from_bfloat16(to_bfloat16(0.15625f)), 0.15625f);  // exact in bf16
  EXPECT_TRUE(std::isnan(from_bfloat16(to_bfloat16(std::nanf("")))));
  EXPECT_TRUE(std::isinf(from_bfloat16(to_bfloat16(3.4e38f))));  // FLT_MAX rounds up to infinity
}

std::vector<float> rounded(std::vector<float> v) {
  for (float& x : v) x = from_bfloat16(to_bfloat16(x));
  return v;
}

// One layer's forward at `bf16` on x, with the slab's weights optionally rounded to bf16 first.
template <class Layer>
std::vector<float> forward(const Conv2dConfig& base, bool bf16, bool round_weights, Dims xd, const std::vector<float>& x) {
  auto ctx = strehl::testing::cpu_context();
  Conv2dConfig config = base;
  config.gemm = true;
  config.bf16 = bf16;
  ParameterSlab slab;
  Layer layer(slab, "layer", config);
  slab.allocate(*ctx);
  slab.initialise(3);
  if (round_weights) {
    const int w = slab.find("layer.weight");
    float* values = slab.value(w);
    const int64_t n = slab.tensor(w).shape.count();
    const auto r = rounded(std::vector<float>(values, values + n));
    std::copy(r.begin(), r.end(), values);
  }
  if (bf16) layer.prepare_inference(*ctx);
  ConstTensor y = layer.forward(*ctx, {x.data(), xd});
  return std::vector<float>(y.data, y.data + y.dims.count());
}

template <class Layer>
void expect_fp32_on_rounded_operands(const Conv2dConfig& config, Dims xd, const std::string& name) {
  const auto x = testing::random_values(xd.count(), 11);
  const auto bf16 = forward<Layer>(config, true, false, xd, x);
  const auto reference = forward<Layer>(config, false, true, xd, rounded(x));
  const auto fp32 = forward<Layer>(config, false, false, xd, x);
  EXPECT_LT(relative_l2(bf16, reference), 1e-6) << name << ": bf16 is fp32 on rounded operands";
  const double cost = relative_l2(bf16, fp32);
  EXPECT_GT(cost, 1e-4) << name << ": the operands were not rounded";
  EXPECT_LT(cost, 1e-2) << name << ": more than bf16's precision lost";
}

TEST(nnBfloat16, GemmConvolutionsAreFp32OnRoundedOperands) {
  expect_fp32_on_rounded_operands<Conv2d>({8, 6, 4, 2, 1, true}, {1, 8, 8, 8}, "conv, batch 1");
  expect_fp32_on_rounded_operands<Conv2d>({5, 4, 3, 1, 1, false}, {3, 5, 6, 6}, "conv, batch 3");
  expect_fp32_on_rounded_operands<ConvTranspose2d>({8, 6, 4, 2, 1, true}, {1, 8, 2, 2}, "transposed conv, batch 1");
  expect_fp32_on_rounded_operands<ConvTranspose2d>({6, 4, 4, 2, 1, false}, {2, 6, 4, 4}, "transposed conv, batch 2");
}

TEST(nnBfloat16, MisuseIsRefusedNamingTheProblem) {
  auto ctx = strehl::testing::cpu_context();
  ParameterSlab slab;
  Conv2dConfig cudnn_bf16{4, 4, 3, 1, 1, false};
  cudnn_bf16.bf16 = true;  // without gemm
  EXPECT_THROW(Conv2d(slab, "a", cudnn_bf16), Error);
  EXPECT_THROW(ConvTranspose2d(slab, "b", cudnn_bf16), Error);
  Conv2dConfig ok = cudnn_bf16;
  ok.gemm = true;
  Conv2d conv(slab, "c", ok);
  slab.allocate(*ctx);
  auto x = testing::random_values(4 * 16, 1);
  try {
    conv.forward(*ctx, {x.data(), {1, 4, 4, 4}});  // before prepare_inference()
    FAIL() << "a bf16 forward without bf16 weights ran";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("prepare_inference"), std::string::npos) << e.what();
  }
  ControlConfig loop;
  loop.unet_math = "bf16";
  loop.unet_conv = "heuristic";
  UNetConfig net;
  try {
    set_loop_inference(net, loop);
    FAIL() << "bf16 on cuDNN was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("control.unet_conv"), std::string::npos) << e.what();
  }
  loop.unet_conv = "gemm";
  set_loop_inference(net, loop);
  EXPECT_TRUE(net.bf16 && net.gemm && !net.tf32);
}

}  // namespace
}  // namespace strehl::nn
