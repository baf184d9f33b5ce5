// The implicit convolution (nn/implicit_convolution.h): for every size it is built for, a 4x4
// convolution, its transposed convolution and a 3x3 convolution (NCHW and NHWC), from one or two
// input sources through their transforms, with an output
// transform, equal the Conv2d / ConvTranspose2d forward of the transformed concat (fp32, and bf16 on
// rounded operands), with the input channels in one chunk or several and partial row groups; the
// U-Net with implicit levels follows its fused forward and reports which levels ran so. On the GPU:
// the kernel follows the CPU, on the paper's shapes too, and repeats its bits (GPU cases skip
// without a GPU).
#include <cmath>
#include <optional>

#include "engine/core/env_switch.h"
#include "nn/implicit_convolution.h"
#include "nn/sac_policy.h"
#include "tests/nn_cases.h"

namespace strehl::nn {
namespace {

using strehl::testing::relative_l2;
using testing::random_values;

// A layer's operands on the host: input sources a (a_channels) and b (the rest), the BatchNorm of a
// (then LeakyReLU), ReLU on b, and the output's bias then tanh.
struct Operands {
  ImplicitLayer layer;
  int a_channels;
  std::vector<float> weight, a, b, mean, var, gamma, beta, bias;
};

Operands operands(const ImplicitLayer& layer, int a_channels, uint32_t seed) {
  const int pixels = layer.size * layer.size, cb = layer.in_channels - a_channels;
  Operands o{layer, a_channels};
  o.weight = random_values(int64_t(layer.in_channels) * layer.out_channels * 16, seed, -0.1f, 0.1f);
  o.a = random_values(int64_t(a_channels) * pixels, seed + 1);
  o.b = random_values(int64_t(cb > 0 ? cb : 1) * pixels, seed + 2);
  o.mean = random_values(a_channels, seed + 3, -0.3f, 0.3f);
  o.var = random_values(a_channels, seed + 4, 0.5f, 2.f);
  o.gamma = random_values(a_channels, seed + 5, 0.5f, 1.5f);
  o.beta = random_values(a_channels, seed + 6, -0.2f, 0.2f);
  o.bias = random_values(layer.out_channels, seed + 7, -0.2f, 0.2f);
  return o;
}

struct Transforms {
  ChannelTransform ta, tb, out;
};

Transforms transforms(const float* mean, const float* var, const float* gamma, const float* beta, const float* bias) {
  Transforms t;
  t.ta = ChannelTransform{mean, var, gamma, beta, 1e-5f}.with_op(PointwiseOp::leaky_relu, 0.2f);
  t.tb = ChannelTransform{}.with_op(PointwiseOp::relu);
  t.out.bias = bias;
  t.out.op = PointwiseOp::tanh;
  return t;
}

float round_bf16(float v) { return from_bfloat16(to_bfloat16(v)); }

// The implicit convolution on ctx.
// (plain_inputs: the sources read without their transforms, to tell a transform's rounding from the sums')
// (tensor_cores: unset, the default; ran_tensor_cores: whether the plan used them)
std::vector<float> implicit_output(const Context& ctx, const Operands& o, bool bf16, int sm_count = 0, int repeats = 1,
                                   bool plain_inputs = false, std::optional<bool> tensor_cores = std::nullopt,
                                   bool* ran_tensor_cores = nullptr) {
  auto upload = [&](const std::vector<float>& v) { return Buffer<float>::from_host(ctx, {int64_t(v.size())}, v); };
  auto w = upload(o.weight), a = upload(o.a), b = upload(o.b), mean = upload(o.mean), var = upload(o.var),
       gamma = upload(o.gamma), beta = upload(o.beta), bias = upload(o.bias);
  Transforms t = transforms(mean.data(), var.data(), gamma.data(), beta.data(), bias.data());
  if (plain_inputs) t.ta = t.tb = ChannelTransform{};
  ImplicitConvolution conv(o.layer);
  conv.prepare(ctx, w.data(), bf16, sm_count, tensor_cores);
  if (ran_tensor_cores) *ran_tensor_cores = conv.plan().tensor_cores;
  const int out_pixels = o.layer.out_size() * o.layer.out_size();
  Buffer<float> y(ctx, {int64_t(o.layer.out_channels) * out_pixels});
  const bool two = o.a_channels < o.layer.in_channels;
  for (int i = 0; i < repeats; ++i)
    conv.forward(ctx, {a.data(), o.a_channels, t.ta, two ? b.data() : nullptr, t.tb}, t.out, y.data());
  return y.download();
}

// The same by the layer on the CPU: the transformed concat (rounded with bf16, as the weights) in.
std::vector<float> layer_output(const Operands& o, bool bf16) {
  auto cpu = strehl::testing::cpu_context();
  const ImplicitLayer& l = o.layer;
  const bool nhwc = l.channels_last;
  const int pixels = l.size * l.size, cb = l.in_channels - o.a_channels;
  const Transforms t = transforms(o.mean.data(), o.var.data(), o.gamma.data(), o.beta.data(), o.bias.data());
  std::vector<float> x(size_t(l.in_channels) * pixels);
  for (int c = 0; c < l.in_channels; ++c)
    for (int p = 0; p < pixels; ++p) {
      const float v = c < o.a_channels ? t.ta(c, o.a[nhwc ? size_t(p) * o.a_channels + c : size_t(c) * pixels + p])
                                       : t.tb(c - o.a_channels, o.b[nhwc ? size_t(p) * cb + c - o.a_channels
                                                                         : size_t(c - o.a_channels) * pixels + p]);
      x[nhwc ? size_t(p) * l.in_channels + c : size_t(c) * pixels + p] = bf16 ? round_bf16(v) : v;
    }
  std::vector<float> w = o.weight;
  if (bf16)
    for (float& v : w) v = round_bf16(v);
  ParameterSlab slab;
  const bool same = l.kind == ImplicitKind::same;
  Conv2dConfig config{l.in_channels, l.out_channels, same ? 3 : 4, same ? 1 : 2, 1, false};
  config.channels_last = nhwc;
  std::unique_ptr<Conv2d> conv;
  std::unique_ptr<ConvTranspose2d> deconv;
  if (l.kind == ImplicitKind::up) deconv = std::make_unique<ConvTranspose2d>(slab, "layer", config);
  else conv = std::make_unique<Conv2d>(slab, "layer", config);
  slab.allocate(*cpu);
  std::copy(w.begin(), w.end(), slab.value(slab.find("layer.weight")));
  auto bx = Buffer<float>::from_host(*cpu, {int64_t(x.size())}, x);
  const ConstTensor in{bx.data(), {1, l.in_channels, l.size, l.size}};
  const ConstTensor y = l.kind == ImplicitKind::up ? deconv->forward(*cpu, in) : conv->forward(*cpu, in);
  std::vector<float> out(y.data, y.data + y.dims.count());
  const int out_pixels = l.out_size() * l.out_size();
  for (size_t i = 0; i < out.size(); ++i) out[i] = t.out(nhwc ? int(i % l.out_channels) : int(i / out_pixels), out[i]);
  return out;
}

// Every built size: 40 input channels (two chunks of 32 after padding to 64, or one with a single
// SM), 100 output channels (row groups of 64, 32 or 8 rows, the last one partial), two sources for
// the transposed layers.
std::vector<Operands> built_cases() {
  std::vector<Operands> cases;
  uint32_t seed = 10;
  for (int size : {2, 4, 8, 16, 32, 64}) cases.push_back(operands({ImplicitKind::down, 40, 100, size}, 40, seed += 10));
  for (int size : {1, 2, 4, 8, 16, 32}) cases.push_back(operands({ImplicitKind::up, 40, 100, size}, 24, seed += 10));
  for (int size : {8, 16, 32, 40, 64})
    for (bool nhwc : {false, true}) cases.push_back(operands({ImplicitKind::same, 40, 100, size, nhwc}, 40, seed += 10));
  cases.push_back(operands({ImplicitKind::same, 40, 100, 16, true}, 24, seed += 10));  // NHWC, two sources
  return cases;
}

std::string name(const Operands& o, bool bf16) {
  return o.layer.describe() + (o.layer.channels_last ? ", NHWC" : "") +
         (o.a_channels < o.layer.in_channels ? ", two sources" : "") + (bf16 ? ", bf16" : ", fp32");
}

TEST(nnImplicit, EveryBuiltSizeEqualsTheLayerOnTheTransformedConcat) {
  auto cpu = strehl::testing::cpu_context();
  for (const Operands& o : built_cases())
    for (bool bf16 : {false, true}) {
      if (bf16 && o.layer.kind == ImplicitKind::same) continue;  // fp32 only
      const auto reference = layer_output(o, bf16);
      for (int sms : {132, 1}) {
        const auto got = implicit_output(*cpu, o, bf16, sms);
        EXPECT_LT(relative_l2(got, reference), 1e-6) << name(o, bf16) << ", " << ImplicitPlan::of(o.layer, sms).chunks << " chunks";
        EXPECT_GT(relative_l2(got, std::vector<float>(got.size(), 0.f)), 0.1) << "a non-trivial output";
      }
    }
  // The chunking the cases rely on: 64 padded channels in 2 chunks by default, 1 with one SM.
  const ImplicitLayer l{ImplicitKind::down, 40, 100, 8};
  EXPECT_EQ(ImplicitPlan::of(l, 132).chunks, 2);
  EXPECT_EQ(ImplicitPlan::of(l, 1).chunks, 1);
  EXPECT_EQ(ImplicitPlan::of(l, 132).padded_in, 64);
}

TEST(nnImplicit, UnbuiltSizesAndWrongInputsAreRefused) {
  EXPECT_THROW(ImplicitConvolution({ImplicitKind::down, 8, 8, 128}), Error);
  EXPECT_THROW(ImplicitConvolution({ImplicitKind::down, 8, 8, 1}), Error);
  EXPECT_THROW(ImplicitConvolution({ImplicitKind::up, 8, 8, 64}), Error);
  EXPECT_THROW(ImplicitConvolution({ImplicitKind::up, 8, 8, 3}), Error);
  EXPECT_THROW(ImplicitConvolution({ImplicitKind::down, 0, 8, 4}), Error);
  EXPECT_THROW(ImplicitConvolution({ImplicitKind::same, 8, 8, 12}), Error);
  try {
    ImplicitConvolution({ImplicitKind::same, 8, 8, 12});
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("3x3 convolution from 12 x 12"), std::string::npos) << e.what();
  }
  auto cpu = strehl::testing::cpu_context();
  ImplicitConvolution conv({ImplicitKind::down, 8, 4, 4});
  Buffer<float> any(*cpu, {8 * 4 * 16});
  EXPECT_THROW(conv.forward(*cpu, {any.data(), 8}, {}, any.data()), Error) << "before prepare()";
  conv.prepare(*cpu, any.data(), false);
  ImplicitConvolution same({ImplicitKind::same, 8, 4, 8});
  EXPECT_THROW(same.prepare(*cpu, any.data(), true), Error) << "bf16 3x3";
  EXPECT_THROW(conv.forward(*cpu, {any.data(), 5}, {}, any.data()), Error) << "3 channels with no source";
  EXPECT_TRUE(conv.takes({1, 8, 4, 4}));
  EXPECT_FALSE(conv.takes({2, 8, 4, 4}));
  EXPECT_FALSE(conv.takes({1, 8, 8, 8}));
}

// The tensor-core kernels' twins on the CPU (their fragments, steps, splits and chunks) equal the layer on
// every built size, in one chunk and several, with partial row tiles (100 rows: 7 tiles of 16): the 4x4
// layers in bf16, the 3x3 ones in fp32 (3xTF32, so within fp32's error of the layer).
// The built sizes and three more output widths for the tensor-core kernels: 64, 16 and 20 rows (one tile,
// and a partial second one).
std::vector<Operands> tensor_core_cases() {
  std::vector<Operands> cases = built_cases();
  cases.push_back(operands({ImplicitKind::up, 48, 64, 16}, 32, 400));
  cases.push_back(operands({ImplicitKind::down, 40, 16, 8}, 40, 410));
  cases.push_back(operands({ImplicitKind::down, 40, 20, 64}, 40, 420));
  return cases;
}

TEST(nnImplicit, TensorCoreTwinsEqualTheLayerOnEveryBuiltSize) {
  auto cpu = strehl::testing::cpu_context();
  const std::vector<Operands> cases = tensor_core_cases();
  int ran = 0;
  for (const Operands& o : cases) {
    const bool bf16 = o.layer.kind != ImplicitKind::same;
    const auto reference = layer_output(o, bf16);
    for (int sms : {132, 1}) {
      bool tensor_cores = false;
      const auto got = implicit_output(*cpu, o, bf16, sms, 1, false, true, &tensor_cores);
      const ImplicitPlan plan = ImplicitPlan::of(o.layer, sms, true);
      ASSERT_TRUE(tensor_cores) << name(o, bf16);
      EXPECT_LT(relative_l2(got, reference), 1e-6) << name(o, bf16) << ", " << plan.chunks << " chunks, "
                                                   << plan.warp_splits << " warp splits";
      ++ran;
    }
  }
  EXPECT_EQ(ran, 52);
  // The plans the cases rely on, and the layers the kernels do not take: one 16-row tile a block and
  // 8 warp splits, unless the split sums of 128-pixel bands need fewer splits; one chunk on one SM.
  EXPECT_EQ(ImplicitPlan::of({ImplicitKind::down, 40, 100, 8}, 132, true).warp_splits, 8);
  EXPECT_EQ(ImplicitPlan::of({ImplicitKind::down, 40, 100, 8}, 132, true).rows_per_block, 16);
  EXPECT_LT(ImplicitPlan::of({ImplicitKind::up, 40, 100, 32}, 132, true).warp_splits, 8);
  EXPECT_EQ(ImplicitPlan::of({ImplicitKind::down, 40, 100, 8}, 1, true).chunks, 1);
  EXPECT_GT(ImplicitPlan::of({ImplicitKind::down, 40, 100, 8}, 132, true).chunks, 1);
  EXPECT_FALSE(ImplicitPlan::of({ImplicitKind::up, 128, 1, 32}, 132, true).tensor_cores) << "one output channel";
  EXPECT_EQ(ImplicitPlan::of({ImplicitKind::down, 4, 64, 64}, 132, true).padded_in, 16) << "not 32: a step is 1 channel";
  EXPECT_EQ(ImplicitPlan::of({ImplicitKind::down, 4, 64, 64}, 132, true).chunks, 1);
  // The paper's levels and the policy's trunk: the card filled, each warp with at least 2 steps.
  const std::vector<ImplicitLayer> paper = {
      {ImplicitKind::down, 4, 64, 64},      {ImplicitKind::down, 64, 128, 32},   {ImplicitKind::down, 128, 256, 16},
      {ImplicitKind::down, 256, 512, 8},    {ImplicitKind::down, 512, 512, 4},   {ImplicitKind::down, 512, 512, 2},
      {ImplicitKind::up, 512, 512, 1},      {ImplicitKind::up, 1024, 512, 2},    {ImplicitKind::up, 1024, 256, 4},
      {ImplicitKind::up, 512, 128, 8},      {ImplicitKind::up, 256, 64, 16},     {ImplicitKind::same, 64, 64, 40, true}};
  for (const ImplicitLayer& l : paper) {
    const ImplicitPlan plan = ImplicitPlan::of(l, 132, true);
    ASSERT_TRUE(plan.tensor_cores) << l.describe();
    const int64_t blocks = int64_t(plan.row_groups) * plan.bands * plan.chunks;
    const bool centre_only = (l.kind == ImplicitKind::down && l.size == 2) || (l.kind == ImplicitKind::up && l.size == 1);
    const double steps = l.kind == ImplicitKind::same ? plan.chunk_channels * 9 / 8.0
                                                      : plan.chunk_channels * (centre_only ? 4 : 16) / 16.0;
    // (the card filled, except by down.0: its 4 channels, padded to 16, make one chunk that halving would
    // leave a warp 1 step of; its 128 blocks are one an SM)
    EXPECT_GE(blocks, l.in_channels < 16 ? 128 : 132) << l.describe();
    EXPECT_GE(steps / plan.warp_splits, 2) << l.describe();
    // the U-Net's levels aim at one block an SM by default (two with STREHL_MMA_ONE_BLOCK=0): a chunk halved
    // once more would double the blocks (the 3x3 layer's chunks are halved to fit shared memory instead)
    if (plan.chunks > 1 && l.kind != ImplicitKind::same)
      EXPECT_LT(blocks, 2 * ImplicitPlan::tensor_blocks_per_sm() * 132) << l.describe();
  }
  bool tensor_cores = true;
  implicit_output(*cpu, cases[0], false, 0, 1, false, true, &tensor_cores);
  EXPECT_FALSE(tensor_cores) << "a 4x4 layer in fp32 runs the lanes";
  implicit_output(*cpu, cases[0], true, 0, 1, false, std::nullopt, &tensor_cores);
  EXPECT_FALSE(tensor_cores) << "the CPU's default: the lanes";
}

std::vector<float> unet_output(const Context& ctx, bool implicit, bool bf16, int batch, std::string* levels) {
  UNetConfig config;
  config.base_width = 8;
  config.gemm = true;
  config.implicit = implicit;
  config.bf16 = bf16;
  const Dims input{batch, 4, 64, 64};
  return testing::unet_eval_output(ctx, config, input, random_values(input.count(), 12, 0.f, 1.f), true, nullptr, levels);
}

TEST(nnImplicit, UNetLevelsFollowTheFusedForward) {
  auto cpu = strehl::testing::cpu_context();
  for (bool bf16 : {false, true}) {
    std::string levels, none;
    const auto implicit = unet_output(*cpu, true, bf16, 1, &levels);
    // bf16: a different sum order can round a deeper level's operand to the neighbouring bfloat16
    EXPECT_LT(relative_l2(implicit, unet_output(*cpu, false, bf16, 1, &none)), bf16 ? testing::kLayerParity : 1e-5)
        << (bf16 ? "bf16" : "fp32");
    EXPECT_EQ(levels, "down.0 down.1 down.2 down.3 down.4 down.5 up.5 up.4 up.3 up.2 up.1 up.0");
    EXPECT_EQ(none, "");
  }
  std::string levels = "?";
  unet_output(*cpu, true, false, 2, &levels);
  EXPECT_EQ(levels, "") << "batch 2 runs the fused forward";
}

// The paper's U-Net levels of at least 16 output channels (width 64: chunks over many blocks, the
// centre-only levels, bands) and the SAC policy's trunk acting on the 40 x 40 grid (NHWC).
std::vector<Operands> paper_cases() {
  return {operands({ImplicitKind::down, 4, 64, 64}, 4, 190),        operands({ImplicitKind::down, 64, 128, 32}, 64, 195),
          operands({ImplicitKind::down, 128, 256, 16}, 128, 250),   operands({ImplicitKind::down, 256, 512, 8}, 256, 200),
          operands({ImplicitKind::down, 512, 512, 4}, 512, 205),    operands({ImplicitKind::down, 512, 512, 2}, 512, 210),
          operands({ImplicitKind::up, 512, 512, 1}, 512, 220),      operands({ImplicitKind::up, 1024, 512, 2}, 512, 230),
          operands({ImplicitKind::up, 1024, 256, 4}, 512, 240),     operands({ImplicitKind::up, 512, 128, 8}, 256, 260),
          operands({ImplicitKind::up, 256, 64, 16}, 128, 270),      operands({ImplicitKind::same, 10, 64, 40, true}, 10, 290),
          operands({ImplicitKind::same, 64, 64, 40, true}, 64, 300)};
}

TEST(nnImplicitGpu, KernelFollowsTheCpuAndRepeatsItsBits) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  std::vector<Operands> cases = built_cases();
  for (const Operands& o : paper_cases()) cases.push_back(o);
  cases.push_back(operands({ImplicitKind::up, 128, 1, 32}, 64, 280));         // the U-Net's output level
  cases.push_back(operands({ImplicitKind::same, 64, 1, 40, true}, 64, 310));  // a policy head
  for (const Operands& o : cases)
    for (bool bf16 : {false, true}) {
      if (bf16 && o.layer.kind == ImplicitKind::same) continue;  // fp32 only
      const auto once = implicit_output(*gpu, o, bf16), on_cpu = implicit_output(*cpu, o, bf16);
      // (on failure: where, and the GPU against the layer itself and in one chunk, to tell the kernel's
      // fault from the input's bf16 rounding)
      EXPECT_LT(relative_l2(once, on_cpu), 1e-5)
          << name(o, bf16) << strehl::testing::worst_difference(once, on_cpu) << "; GPU vs the layer "
          << relative_l2(once, layer_output(o, bf16)) << "; in one chunk, GPU vs CPU "
          << relative_l2(implicit_output(*gpu, o, bf16, 1), implicit_output(*cpu, o, bf16, 1))
          << "; without the input transforms, GPU vs CPU "
          << relative_l2(implicit_output(*gpu, o, bf16, 0, 1, true), implicit_output(*cpu, o, bf16, 0, 1, true))
          << "; the same case in fp32, GPU vs CPU " << relative_l2(implicit_output(*gpu, o, false), implicit_output(*cpu, o, false));
      EXPECT_EQ(implicit_output(*gpu, o, bf16, 0, 3), once) << name(o, bf16) << ": three forwards, the same bits";
    }
}

// The tensor-core kernels against their CPU twins, on the built sizes, the paper's levels and the SAC
// policy's trunk (tolerance: the tensor cores' order of sums inside a product), the same bits in three
// forwards, and one chunk too.
TEST(nnImplicitGpu, TensorCoreKernelFollowsItsCpuTwin) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  std::vector<Operands> cases = tensor_core_cases();
  for (const Operands& o : paper_cases()) cases.push_back(o);
  for (const Operands& o : cases) {
    const bool bf16 = o.layer.kind != ImplicitKind::same;
    for (int sms : {132, 1}) {
      bool on_gpu_tc = false, on_cpu_tc = false;
      const auto once = implicit_output(*gpu, o, bf16, sms, 1, false, true, &on_gpu_tc);
      const auto twin = implicit_output(*cpu, o, bf16, sms, 1, false, true, &on_cpu_tc);
      ASSERT_TRUE(on_gpu_tc && on_cpu_tc) << name(o, bf16);
      EXPECT_LT(relative_l2(once, twin), 1e-5) << name(o, bf16) << ", " << sms << " SMs"
                                               << strehl::testing::worst_difference(once, twin) << "; against the layer "
                                               << relative_l2(once, layer_output(o, bf16));
      if (sms == 132) EXPECT_EQ(implicit_output(*gpu, o, bf16, sms, 3, false, true), once) << name(o, bf16) << ": three forwards";
    }
  }
}

TEST(nnImplicitGpu, UNetLevelsFollowTheFusedForwardAndTheCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  for (bool bf16 : {false, true}) {
    std::string levels;
    const auto implicit = unet_output(*gpu, true, bf16, 1, &levels);
    EXPECT_EQ(levels, "down.0 down.1 down.2 down.3 down.4 down.5 up.5 up.4 up.3 up.2 up.1 up.0");
    EXPECT_LT(relative_l2(implicit, unet_output(*gpu, false, bf16, 1, nullptr)), bf16 ? testing::kLayerParity : 1e-5)
        << (bf16 ? "bf16" : "fp32");
    EXPECT_LT(relative_l2(implicit, unet_output(*cpu, true, bf16, 1, nullptr)), testing::kLayerParity) << (bf16 ? "bf16" : "fp32");
  }
}

// The paper's policy acting at batch 1 (40 x 40, NCHW and NHWC): its mean action and a sample. With
// STREHL_IMPLICIT_CONV=1 (device_run.sh) every layer, heads included, runs by the implicit kernel.
std::vector<float> policy_actions(const Context& ctx, bool channels_last) {
  GaussianPolicyConfig config;
  config.channels_last = channels_last;
  config.head_weight_init = Initialiser::xavier_uniform();  // (the paper's zero heads would give zero actions)
  ParameterSlab slab;
  GaussianPolicy policy(slab, config);
  slab.allocate(ctx);
  slab.initialise(21);
  const int G = config.grid_px;
  auto mask = Buffer<float>::from_host(ctx, {G * G}, std::vector<float>(size_t(G) * G, 1.f));
  policy.set_mask(mask.data());
  const Dims s{1, config.state_channels, G, G};
  auto state = Buffer<float>::from_host(ctx, {s.count()}, random_values(s.count(), 22));
  std::vector<float> out(size_t(2) * G * G);
  ctx.copy_to_host(out.data(), policy.deterministic_action(ctx, {state.data(), s}).data, sizeof(float) * G * G);
  ctx.copy_to_host(out.data() + G * G, policy.sample(ctx, {state.data(), s}, PolicyNoise{5, 3}).action.data,
                   sizeof(float) * G * G);
  return out;
}

TEST(nnImplicitGpu, PolicyActsAtBatchOneAsOnTheCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  std::cout << "STREHL_IMPLICIT_CONV=" << env_switch(kImplicitConvolution) << "\n";
  for (bool nhwc : {false, true}) {
    const auto on_gpu = policy_actions(*gpu, nhwc), on_cpu = policy_actions(*cpu, nhwc);
    EXPECT_LT(relative_l2(on_gpu, on_cpu), testing::kLayerParity) << (nhwc ? "NHWC" : "NCHW");
    EXPECT_GT(relative_l2(on_cpu, std::vector<float>(on_cpu.size(), 0.f)), 0.1) << "non-trivial actions";
  }
}

}  // namespace
}  // namespace strehl::nn
