// The streamed formulation (control.unet_conv: streamed): the transposed convolutions' prepared
// (out k k) x in weight layout gives the same forward as the plain GEMM one on the CPU (fp32 and
// bf16), and on the GPU the weight-streaming kernel equals cuBLAS for every column count it takes
// and the streamed U-Net follows the CPU (GPU cases skip without a GPU).
#include "engine/core/gemm.h"
#include "nn/streamed_gemm.h"
#include "tests/nn_cases.h"
#include "tests/test_inputs.h"

namespace strehl::nn {
namespace {

using strehl::testing::relative_l2;

std::vector<float> transposed_forward(const Context& ctx, bool streamed, bool bf16, Dims xd, const std::vector<float>& x) {
  Conv2dConfig config{6, 4, 4, 2, 1, true};
  config.gemm = true;
  config.streamed = streamed;
  config.bf16 = bf16;
  ParameterSlab slab;
  ConvTranspose2d layer(slab, "deconv", config);
  slab.allocate(ctx);
  slab.initialise(5);
  layer.prepare_inference(ctx);
  auto bx = Buffer<float>::from_host(ctx, {xd.count()}, x);
  ConstTensor y = layer.forward(ctx, {bx.data(), xd});
  return strehl::testing::download(ctx, y.data, size_t(y.dims.count()));
}

TEST(nnStreamed, TransposedConvRowsLayoutMatchesTheGemmForward) {
  auto cpu = strehl::testing::cpu_context();
  for (bool bf16 : {false, true})
    for (int n : {1, 2}) {
      const Dims xd{n, 6, 2, 2};
      const auto x = testing::random_values(xd.count(), 3 + n);
      EXPECT_LT(relative_l2(transposed_forward(*cpu, true, bf16, xd, x), transposed_forward(*cpu, false, bf16, xd, x)), 1e-6)
          << (bf16 ? "bf16" : "fp32") << ", batch " << n;
    }
  Conv2dConfig c{4, 4, 3};
  c.streamed = true;  // without gemm
  ParameterSlab slab;
  EXPECT_THROW(Conv2d(slab, "a", c), Error);
  EXPECT_THROW(ConvTranspose2d(slab, "b", c), Error);
}

// The kernel against cuBLAS on the same operands, fp32 and bf16 (cuBLAS widens bf16 to fp32 sums too),
// one after the other on the same arrival counts: a split product that left them nonzero would leave
// the zeroed output as it was for the second.
void expect_kernel_equals_cublas(const Context& gpu, int m, int n, int k) {
  const auto w = testing::random_values(int64_t(m) * k, 1), x = testing::random_values(int64_t(k) * n, 2);
  auto bw = Buffer<float>::from_host(gpu, {int64_t(m) * k}, w), bx = Buffer<float>::from_host(gpu, {int64_t(k) * n}, x);
  Buffer<float> streamed(gpu, {int64_t(m) * n}), reference(gpu, {int64_t(m) * n});
  const size_t partial_bytes = streamed_gemm_workspace_bytes(gpu, m, n, k);
  Buffer<float> partials(gpu, {int64_t(partial_bytes / sizeof(float)) + 1});
  const std::string shape = "m " + std::to_string(m) + ", n " + std::to_string(n) + ", k " + std::to_string(k);
  StreamedGemmCounts counts;
  streamed.fill_zero();
  ASSERT_TRUE(streamed_gemm(gpu, m, n, k, bw.data(), bx.data(), streamed.data(), partials.data(), counts)) << shape;
  gemm(gpu, Transpose::no, Transpose::no, n, m, k, 1.f, bx.data(), n, bw.data(), k, 0.f, reference.data(), n);
  EXPECT_LT(relative_l2(streamed.download(), reference.download()), 1e-5) << "fp32, " << shape;
  Buffer<bfloat16_bits> hw(gpu, {int64_t(m) * k}), hx(gpu, {int64_t(k) * n});
  convert_to_bfloat16(gpu, int64_t(m) * k, bw.data(), hw.data());
  convert_to_bfloat16(gpu, int64_t(k) * n, bx.data(), hx.data());
  streamed.fill_zero();
  ASSERT_TRUE(streamed_gemm(gpu, m, n, k, hw.data(), hx.data(), streamed.data(), partials.data(), counts)) << shape;
  gemm_bf16(gpu, Transpose::no, Transpose::no, n, m, k, 1.f, hx.data(), n, hw.data(), k, 0.f, reference.data(), n);
  EXPECT_LT(relative_l2(streamed.download(), reference.download()), 1e-5) << "bf16, " << shape;
}

TEST(nnStreamedGpu, KernelEqualsCublasForEveryColumnCount) {
  STREHL_GPU_OR_SKIP(gpu);
  // A partial last block of rows, K split into chunks with a shorter last one.
  for (int n : {1, 2, 3, 4, 5, 8, 11, 16}) expect_kernel_equals_cublas(*gpu, 37, n, 1028);
  // The U-Net's deep shapes: 512 rows of 8192 (convolutions), 8192 rows of 512 (transposed); one too small to split.
  for (int n : {1, 4, 16}) expect_kernel_equals_cublas(*gpu, 512, n, 8192);
  expect_kernel_equals_cublas(*gpu, 8192, 1, 512);
  expect_kernel_equals_cublas(*gpu, 5, 3, 8);
  Buffer<float> any(*gpu, {64 * 17});
  StreamedGemmCounts counts;
  EXPECT_FALSE(streamed_gemm(*gpu, 4, 17, 16, any.data(), any.data(), any.data(), any.data(), counts))
      << "more than 16 columns";
  EXPECT_FALSE(streamed_gemm(*gpu, 4, 2, 18, any.data(), any.data(), any.data(), any.data(), counts))
      << "k not a multiple of 4";
}

TEST(nnStreamedGpu, UNetEvalFollowsTheCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = strehl::testing::cpu_context();
  for (bool bf16 : {false, true}) {
    UNetConfig config;
    config.base_width = 8;
    config.gemm = config.streamed = true;
    config.bf16 = bf16;
    const Dims input{1, 4, 64, 64};
    const auto x = testing::random_values(input.count(), 12, 0.f, 1.f);
    EXPECT_LT(relative_l2(testing::unet_eval_output(*gpu, config, input, x), testing::unet_eval_output(*cpu, config, input, x)),
              testing::kLayerParity)
        << (bf16 ? "bf16" : "fp32");
  }
}

}  // namespace
}  // namespace strehl::nn
