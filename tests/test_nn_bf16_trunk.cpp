// The SAC trunks' mixed precision (sac.math: bf16; nn/bf16_activations.h, Conv2d::forward_bf16,
// ConvReluStackConfig::bf16): the bf16 passes on hand-worked values; a bf16 layer and stack follow the
// fp32 ones to bf16's precision (and differ from them, so the bf16 path did run); the GPU's cuDNN bf16
// kernels follow the CPU twin.
#include <cmath>

#include "nn/bf16_activations.h"
#include "nn/conv2d.h"
#include "nn/conv_relu_stack.h"
#include "tests/nn_harness.h"

namespace strehl::nn {
namespace {

using strehl::testing::relative_l2;
using testing::random_values;

std::vector<bfloat16_bits> to_bf16(const std::vector<float>& v) {
  std::vector<bfloat16_bits> b(v.size());
  for (size_t i = 0; i < v.size(); ++i) b[i] = to_bfloat16(v[i]);
  return b;
}

std::vector<float> to_float(const std::vector<bfloat16_bits>& b) {
  std::vector<float> v(b.size());
  for (size_t i = 0; i < b.size(); ++i) v[i] = from_bfloat16(b[i]);
  return v;
}

std::vector<float> download_bf16(const Context& ctx, const bfloat16_bits* p, int64_t n) {
  std::vector<bfloat16_bits> b(static_cast<size_t>(n));
  ctx.copy_to_host(b.data(), p, sizeof(bfloat16_bits) * n);
  return to_float(b);
}

std::vector<float> download(const Context& ctx, const float* p, int64_t n) {
  std::vector<float> v(static_cast<size_t>(n));
  ctx.copy_to_host(v.data(), p, sizeof(float) * n);
  return v;
}

TEST(nnBf16Trunk, BiasReluAndItsGradientOnHandValues) {
  auto ctx = strehl::testing::cpu_context();
  // One pixel row of 8 channels (the octet pass) and a batch of 2 pixels.
  const Dims d{2, 8, 1, 1};
  std::vector<float> bias = {0.5f, -0.5f, 0.f, 1.f, -2.f, 0.25f, 0.f, 3.f};
  std::vector<float> y = {1.f, 1.f, -1.f, 0.f, 1.f, 1.f, 0.f, -3.5f,   // pixel 0
                          -1.f, 0.25f, 2.f, -1.f, 2.5f, -0.25f, 1.f, 0.f};  // pixel 1
  Buffer<bfloat16_bits> yb = Buffer<bfloat16_bits>::from_host(*ctx, {16}, to_bf16(y));
  std::vector<float> y_fp32(16);  // the same epilogue writing fp32 (a trunk's last stage)
  add_channel_bias_relu_bfloat16_to_float(*ctx, ConstBf16Tensor(yb.data(), d), bias.data(), {y_fp32.data(), d});
  add_channel_bias_relu_bfloat16(*ctx, {yb.data(), d}, bias.data());
  const std::vector<float> expected = {1.5f, 0.5f, 0.f, 1.f, 0.f, 1.25f, 0.f, 0.f,
                                       0.f, 0.f, 2.f, 0.f, 0.5f, 0.f, 1.f, 3.f};
  EXPECT_EQ(to_float(yb.download()), expected);
  EXPECT_EQ(y_fp32, expected);
  // 1 + 2^-9 rounds to 1 in bf16: the pass rounds its fp32 sum once.
  std::vector<float> one = {1.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f};
  std::vector<float> tiny_bias = {0x1p-9f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f};
  Buffer<bfloat16_bits> ob = Buffer<bfloat16_bits>::from_host(*ctx, {8}, to_bf16(one));
  add_channel_bias_relu_bfloat16(*ctx, {ob.data(), {1, 8, 1, 1}}, tiny_bias.data());
  EXPECT_EQ(ob.download()[0], to_bfloat16(1.f));

  const std::vector<float> dy = {1.f, 2.f, 3.f, 4.f, 5.f, 6.f, 7.f, 8.f, -1.f, -2.f, -3.f, -4.f, -5.f, -6.f, -7.f, -8.f};
  Buffer<bfloat16_bits> dyb = Buffer<bfloat16_bits>::from_host(*ctx, {16}, to_bf16(dy)), dz(*ctx, {16});
  std::vector<float> db(8, 10.f);  // accumulated into
  relu_gradient_bfloat16(*ctx, ConstBf16Tensor(yb.data(), d), ConstBf16Tensor(dyb.data(), d), {dz.data(), d},
                         db.data());
  // dz where the output is > 0 (the ReLU's zeros, ties included, pass nothing)
  const std::vector<float> dz_expected = {1.f, 2.f, 0.f, 4.f, 0.f, 6.f, 0.f, 0.f,
                                          0.f, 0.f, -3.f, 0.f, -5.f, 0.f, -7.f, -8.f};
  EXPECT_EQ(to_float(dz.download()), dz_expected);
  const std::vector<float> db_expected = {11.f, 12.f, 7.f, 14.f, 5.f, 16.f, 3.f, 2.f};
  EXPECT_EQ(db, db_expected);
  // From fp32 y and dy: dy is rounded to bf16 (1 + 2^-9 to 1) where the mask passes it.
  std::vector<float> dy_fp32 = dy, db_fp32(8, 10.f);
  dy_fp32[0] = 1.f + 0x1p-9f;
  Buffer<bfloat16_bits> dz_fp32(*ctx, {16});
  relu_gradient_float_to_bfloat16(*ctx, {expected.data(), d}, {dy_fp32.data(), d}, {dz_fp32.data(), d}, db_fp32.data());
  EXPECT_EQ(to_float(dz_fp32.download()), dz_expected);
  EXPECT_EQ(db_fp32, db_expected);
}

TEST(nnBf16Trunk, WeightCopiesPermuteAndRound) {
  auto ctx = strehl::testing::cpu_context();
  const int K = 2, C = 3, R = 2, S = 2;
  std::vector<float> kcrs(K * C * R * S);
  for (size_t i = 0; i < kcrs.size(); ++i) kcrs[i] = 1.f + float(i) * 0x1p-10f;  // not all exact in bf16
  std::vector<bfloat16_bits> krsc(kcrs.size());
  kcrs_to_krsc_bfloat16(*ctx, K, C, R, S, C, kcrs.data(), krsc.data());
  for (int k = 0; k < K; ++k)
    for (int c = 0; c < C; ++c)
      for (int t = 0; t < R * S; ++t)
        EXPECT_EQ(krsc[(k * R * S + t) * C + c], to_bfloat16(kcrs[(k * C + c) * R * S + t])) << k << c << t;
  std::vector<float> sum(kcrs.size(), 0.5f);
  add_krsc_bfloat16_to_kcrs(*ctx, K, C, R, S, C, krsc.data(), sum.data());
  for (size_t i = 0; i < kcrs.size(); ++i) EXPECT_EQ(sum[i], 0.5f + from_bfloat16(to_bfloat16(kcrs[i]))) << i;
}

// The copies that pad a layer of few input channels to kBf16ChannelMultiple for cuDNN (Conv2d's bf16 GPU
// path): zero weights and zero channels in the padding, the real values in place, the padding stripped.
TEST(nnBf16Trunk, PaddedCopiesFillZerosAndStripThem) {
  auto ctx = strehl::testing::cpu_context();
  const int K = 2, C = 3, R = 3, S = 3, P = kBf16ChannelMultiple;
  const std::vector<float> kcrs = random_values(K * C * R * S, 30);
  std::vector<bfloat16_bits> krsc(K * R * S * P, bfloat16_bits(0x3f80));  // 1.0: must all be overwritten
  kcrs_to_krsc_bfloat16(*ctx, K, C, R, S, P, kcrs.data(), krsc.data());
  for (int k = 0; k < K; ++k)
    for (int t = 0; t < R * S; ++t)
      for (int c = 0; c < P; ++c)
        EXPECT_EQ(krsc[(k * R * S + t) * P + c], c < C ? to_bfloat16(kcrs[(k * C + c) * R * S + t]) : 0) << k << t << c;
  std::vector<float> sum(kcrs.size(), 0.25f);
  add_krsc_bfloat16_to_kcrs(*ctx, K, C, R, S, P, krsc.data(), sum.data());
  for (size_t i = 0; i < kcrs.size(); ++i) EXPECT_EQ(sum[i], 0.25f + from_bfloat16(to_bfloat16(kcrs[i]))) << i;
  EXPECT_THROW(kcrs_to_krsc_bfloat16(*ctx, K, C, R, S, C - 1, kcrs.data(), krsc.data()), Error);

  const int64_t pixels = 7;
  const std::vector<bfloat16_bits> x = to_bf16(random_values(pixels * C, 31));
  std::vector<bfloat16_bits> padded(pixels * P, bfloat16_bits(0x3f80)), stripped(pixels * C);
  copy_channels_bfloat16(*ctx, pixels, C, x.data(), P, padded.data());
  for (int64_t p = 0; p < pixels; ++p)
    for (int c = 0; c < P; ++c) EXPECT_EQ(padded[p * P + c], c < C ? x[p * C + c] : 0) << p << c;
  copy_channels_bfloat16(*ctx, pixels, P, padded.data(), C, stripped.data());
  EXPECT_EQ(stripped, x);
}

// One channels-last 3x3 conv + bias + ReLU layer, forward and backward, in fp32 or on bf16 activations.
struct ConvRun {
  std::vector<float> y, dx, dw, db;
};
// NHWC host values of c channels a pixel <-> stored with `stored` channels, the extra ones zero.
std::vector<bfloat16_bits> pad_pixels(const std::vector<bfloat16_bits>& v, int c, int stored) {
  std::vector<bfloat16_bits> out(v.size() / c * stored, 0);
  for (size_t p = 0; p < v.size() / c; ++p)
    for (int k = 0; k < c; ++k) out[p * stored + k] = v[p * c + k];
  return out;
}
std::vector<float> strip_pixels(const std::vector<float>& v, int stored, int c) {
  std::vector<float> out(v.size() / stored * c);
  for (size_t p = 0; p < v.size() / stored; ++p)
    for (int k = 0; k < c; ++k) out[p * c + k] = v[p * stored + k];
  return out;
}

// stored_padded: the bf16 input (and so dx) stored with bf16_input_channels() channels a pixel.
ConvRun run_conv(const Context& ctx, bool bf16, Dims xd, int out, bool stored_padded = false) {
  ParameterSlab slab;
  Conv2dConfig c{xd.c, out, 3, 1, 1, true, Initialiser::xavier_uniform(), Initialiser::zeros(), false, true, false, true};
  Conv2d conv(slab, "conv", c);
  slab.allocate(ctx);
  slab.initialise(5);
  const int bias = slab.find("conv.bias"), weight = slab.find("conv.weight");
  ctx.copy_to_device(slab.value(bias), random_values(out, 6, -0.3f, 0.3f).data(), sizeof(float) * out);
  slab.zero_grad();
  const Dims yd{xd.n, out, xd.h, xd.w};
  const auto x = random_values(xd.count(), 7), dy = random_values(yd.count(), 8);  // NHWC
  ConvRun r;
  if (bf16) {
    const int stored = stored_padded ? conv.bf16_input_channels() : xd.c;
    const Dims sd{xd.n, stored, xd.h, xd.w};
    const auto xb = Buffer<bfloat16_bits>::from_host(ctx, {sd.count()}, pad_pixels(to_bf16(x), xd.c, stored));
    const auto dyb = Buffer<bfloat16_bits>::from_host(ctx, {yd.count()}, to_bf16(dy));
    const ConstBf16Tensor y = conv.forward_bf16(ctx, {xb.data(), sd});
    r.y = download_bf16(ctx, y.data, yd.count());
    const ConstBf16Tensor dx = conv.backward_bf16(ctx, {xb.data(), sd}, {dyb.data(), yd});
    EXPECT_EQ(dx.dims, sd) << "dx in x's layout";
    r.dx = strip_pixels(download_bf16(ctx, dx.data, sd.count()), stored, xd.c);
  } else {
    const auto xf = Buffer<float>::from_host(ctx, {xd.count()}, x), dyf = Buffer<float>::from_host(ctx, {yd.count()}, dy);
    const ConstTensor y = conv.forward(ctx, {xf.data(), xd});
    r.y = download(ctx, y.data, yd.count());
    const ConstTensor dx = conv.backward(ctx, {xf.data(), xd}, {dyf.data(), yd});
    r.dx = download(ctx, dx.data, xd.count());
  }
  r.dw = download(ctx, slab.grad(weight), int64_t(out) * xd.c * 9);
  r.db = download(ctx, slab.grad(bias), out);
  return r;
}

void expect_close(const ConvRun& a, const ConvRun& ref, double tolerance, const std::string& what) {
  EXPECT_LT(relative_l2(a.y, ref.y), tolerance) << what << ": y";
  EXPECT_LT(relative_l2(a.dx, ref.dx), tolerance) << what << ": dx";
  EXPECT_LT(relative_l2(a.dw, ref.dw), tolerance) << what << ": dw";
  EXPECT_LT(relative_l2(a.db, ref.db), tolerance) << what << ": db";
}

const Dims kConvInput{3, 16, 6, 5};  // 16 -> 16 channels: the octet passes

// bf16 carries 8 significant bits (relative rounding 2^-9): the layer stays within a few of those of
// fp32, and is not fp32 (the bf16 path ran).
TEST(nnBf16Trunk, LayerFollowsFp32ToBf16Precision) {
  auto ctx = strehl::testing::cpu_context();
  const ConvRun bf16 = run_conv(*ctx, true, kConvInput, 16), fp32 = run_conv(*ctx, false, kConvInput, 16);
  expect_close(bf16, fp32, 2e-2, "bf16 vs fp32");
  EXPECT_GT(relative_l2(bf16.y, fp32.y), 1e-4);
  EXPECT_GT(relative_l2(bf16.dw, fp32.dw), 1e-5);
}

// A layer of 3 input channels takes its input stored with 8 (zero padding channels, the trunk's layout
// for cuDNN's tensor cores) and gives the unpadded input's bits; the layout converters pad and strip.
TEST(nnBf16Trunk, PaddedInputGivesTheUnpaddedResults) {
  auto ctx = strehl::testing::cpu_context();
  const Dims few{3, 3, 6, 5};
  const ConvRun padded = run_conv(*ctx, true, few, 16, true), plain = run_conv(*ctx, true, few, 16, false);
  EXPECT_EQ(padded.y, plain.y);
  EXPECT_EQ(padded.dx, plain.dx);
  EXPECT_EQ(padded.dw, plain.dw);
  EXPECT_EQ(padded.db, plain.db);

  const std::vector<float> nchw = random_values(few.count(), 40);
  const auto in = Buffer<float>::from_host(*ctx, {few.count()}, nchw);
  for (int stored : {3, 8, 10}) {  // as given; 16-byte octets; one value at a time
    Buffer<bfloat16_bits> nhwc(*ctx, {few.n * few.plane() * stored});
    nchw_to_nhwc_bfloat16(*ctx, few, in.data(), stored, nhwc.data());
    const std::vector<bfloat16_bits> h = nhwc.download();
    for (int n = 0; n < few.n; ++n)
      for (int64_t p = 0; p < few.plane(); ++p)
        for (int c = 0; c < stored; ++c)
          EXPECT_EQ(h[(n * few.plane() + p) * stored + c],
                    c < few.c ? to_bfloat16(nchw[(n * few.c + c) * few.plane() + p]) : 0) << stored << n << p << c;
    Buffer<float> back(*ctx, {few.count()});
    nhwc_bfloat16_to_nchw(*ctx, few, stored, nhwc.data(), back.data());
    const std::vector<float> b = back.download();
    for (int64_t i = 0; i < few.count(); ++i) EXPECT_EQ(b[i], from_bfloat16(to_bfloat16(nchw[i]))) << stored << i;
  }
  Buffer<bfloat16_bits> small(*ctx, {few.count()});
  EXPECT_THROW(nchw_to_nhwc_bfloat16(*ctx, few, in.data(), 2, small.data()), Error);
}

TEST(nnParity, Bf16LayerForwardAndBackward) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  // The same rounded operands; cuDNN sums in another order, so single bf16 roundings may differ by one step.
  expect_close(run_conv(*gpu, true, kConvInput, 16), run_conv(*cpu, true, kConvInput, 16), 1e-2, "GPU vs CPU");
  // 3 input channels: the GPU pads them to 8 for cuDNN (zero channels, zero weights), the CPU does not
  const Dims few{3, 3, 6, 5};
  expect_close(run_conv(*gpu, true, few, 16), run_conv(*cpu, true, few, 16), 1e-2, "GPU vs CPU, 3 -> 16 channels");
  expect_close(run_conv(*gpu, true, few, 16, true), run_conv(*cpu, true, few, 16), 1e-2,
               "GPU vs CPU, 3 -> 16 channels stored as 8");
}

// Random integers in [-1, 1] (-1, 0 and 1 with probabilities 1/4, 1/2, 1/4): with these for inputs,
// weights, biases and output gradients every sum below is an integer, exact in fp32 and, up to 256,
// in bf16's 8 bits, so both precisions see the same ReLU masks (ties at zero included) and differ only
// where a large sum rounds. With arbitrary values a few pre-activations within bf16's rounding of zero
// flip their mask, and in a network this small each flip moves a gradient by percents.
std::vector<float> small_integers(int64_t n, uint32_t seed) {
  std::vector<float> v = random_values(n, seed, -1.f, 1.f);
  for (float& x : v) x = std::round(x);
  return v;
}

// A 3-stage trunk as the policy's (state channels 3 -> 8 -> 8 -> 8), or one stage: output, parameter gradients and
// the gradient of input channel 1; weights, biases, input and output gradient small integers, or
// xavier-uniform weights and uniform values in [-1, 1].
struct StackRun {
  std::vector<float> y, grads, channel_grad;
};
StackRun run_stack(const Context& ctx, bool bf16, bool integers, int stages = 3) {
  ParameterSlab slab;
  ConvReluStackConfig config{3, 8, stages};
  config.channels_last = true;
  config.bf16 = bf16;
  ConvReluStack stack(slab, "pi_list", config);
  slab.allocate(ctx);
  slab.initialise(20);
  uint32_t seed = 20;
  if (integers)
    for (const SlabTensor& t : slab.tensors()) {
      const auto v = small_integers(t.shape.count(), seed++);
      ctx.copy_to_device(slab.value(slab.find(t.name)), v.data(), sizeof(float) * v.size());
    }
  slab.zero_grad();
  const int batch = 5;  // above kSmallBatch: the bf16 stages run
  const Dims xd{batch, 3, 5, 6}, yd{batch, 8, 5, 6};
  auto values = [&](int64_t n, uint32_t s) { return integers ? small_integers(n, s) : random_values(n, s); };
  const auto x = Buffer<float>::from_host(ctx, {xd.count()}, values(xd.count(), 10));
  const auto dy = Buffer<float>::from_host(ctx, {yd.count()}, values(yd.count(), 11));
  StackRun r;
  const ConstTensor y = stack.forward(ctx, {x.data(), xd});
  r.y = download(ctx, y.data, yd.count());
  r.channel_grad = download(ctx, stack.input_channel_backward(ctx, {dy.data(), yd}, 1).data, int64_t(batch) * 30);
  r.grads = download(ctx, slab.grads(), slab.parameter_count());
  return r;
}

TEST(nnBf16Trunk, StackFollowsFp32ToBf16Precision) {
  auto ctx = strehl::testing::cpu_context();
  // Integers: the same masks and, where no sum passes 256, the same values.
  for (int stages : {1, 3}) {
    const StackRun bf16 = run_stack(*ctx, true, true, stages), fp32 = run_stack(*ctx, false, true, stages);
    int flips = 0;
    for (size_t i = 0; i < fp32.y.size(); ++i) flips += (bf16.y[i] > 0) != (fp32.y[i] > 0);
    EXPECT_EQ(flips, 0) << stages << " stages";
    EXPECT_LT(relative_l2(bf16.y, fp32.y), 4e-3) << stages << " stages";
    EXPECT_LT(relative_l2(bf16.grads, fp32.grads), 4e-3) << stages << " stages";
    EXPECT_LT(relative_l2(bf16.channel_grad, fp32.channel_grad), 4e-3) << stages << " stages";
  }
  // Arbitrary values: the output within bf16's precision of fp32's, and rounded (the bf16 stages ran).
  const StackRun bf16_any = run_stack(*ctx, true, false), fp32_any = run_stack(*ctx, false, false);
  EXPECT_LT(relative_l2(bf16_any.y, fp32_any.y), 2e-2);
  EXPECT_GT(relative_l2(bf16_any.y, fp32_any.y), 1e-4);
}

TEST(nnParity, Bf16StackForwardAndBackward) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  // Integer sums are exact in any order: cuDNN's bf16 kernels and the CPU twin agree to the bit,
  // unless cuDNN picks a transform algorithm (Winograd), whose fp32 arithmetic moves a rounding.
  for (bool integers : {true, false}) {
    const StackRun g = run_stack(*gpu, true, integers), c = run_stack(*cpu, true, integers);
    const double tolerance = integers ? 1e-3 : 1e-2;
    EXPECT_LT(relative_l2(g.y, c.y), tolerance) << integers;
    EXPECT_LT(relative_l2(g.grads, c.grads), tolerance) << integers;
    EXPECT_LT(relative_l2(g.channel_grad, c.channel_grad), tolerance) << integers;
  }
}

TEST(nnBf16Trunk, RefusesTheNchwLayoutAndOddWidths) {
  ParameterSlab slab;
  ConvReluStackConfig nchw{3, 8, 2};
  nchw.bf16 = true;
  EXPECT_THROW(ConvReluStack(slab, "a", nchw), Error);
  ConvReluStackConfig odd{3, 6, 2};
  odd.bf16 = odd.channels_last = true;
  try {
    ConvReluStack(slab, "b", odd);
    ADD_FAILURE() << "a bf16 stack of width 6 was built";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("multiple of 8"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace strehl::nn
