#include "nn/tap_convolution.h"

#include <algorithm>

#include "engine/core/env_switch.h"
#include "engine/core/gemm.h"
#include "kernels/float4_access.h"
#include "kernels/launch.h"
#include "nn/channel_bias.h"

namespace strehl::nn {

#if defined(__CUDACC__)
namespace {
constexpr int kMaxTaps = 9;  // 3 x 3 kernels and smaller
constexpr int kMaxStagedChannels = 1024;  // the weights staged in shared memory: at most 36 KiB

// STREHL_TAP_KERNELS=1: our kernels run the three NHWC products; by default cuBLAS does (env_switch.h).
// Off by default: on the H100 both versions made the TF32 update slower (11.48 and 11.16 ms against
// cuBLAS's 10.3; profiling/results/sac_speed.md sections 9 and 10).
bool own_tap_kernels() {
  static const bool on = env_switch(kTapKernels);
  return on;
}

// wr[j][t] = w[(4 q + j) K + t] (zero past K), through shared memory (`count` = C K floats of dynamic
// shared memory): read from global memory directly, the threads of a warp touched 16 lines a load,
// and the input gradient spent most of its time there.
__device__ void load_weights_to_registers(const float* __restrict__ w, int count, int q, int K,
                                          float (&wr)[4][kMaxTaps]) {
  extern __shared__ float staged_weights[];
  for (int i = threadIdx.x; i < count; i += blockDim.x) staged_weights[i] = w[i];
  __syncthreads();
  // Every index into wr is a constant after unrolling: it stays in registers.
#pragma unroll
  for (int j = 0; j < 4; ++j)
#pragma unroll
    for (int t = 0; t < kMaxTaps; ++t) wr[j][t] = t < K ? staged_weights[(4 * q + j) * K + t] : 0.f;
}

// The NHWC forward's product T[t rows + r] = sum_c x[r C + c] w[c K + t] at HBM speed: Lanes = C / 4
// consecutive threads share a row (one 16-byte load each, coalesced along the row), each holding its
// four channels' weights in registers, and add their partial sums by shuffles. cuBLAS ran this
// product (409,600 x 64 times 64 x 9 at batch 256) at 1.4 TB/s, 75 us (ncu, H100).
template <int Lanes>
__global__ void nhwc_taps_kernel(const float* __restrict__ x, const float* __restrict__ w, int64_t rows, int K,
                                 float* __restrict__ taps) {
  constexpr int kRowsPerWarp = 32 / Lanes;
  const int lane = threadIdx.x % Lanes, slot = threadIdx.x % 32 / Lanes;
  float wr[4][kMaxTaps];
  load_weights_to_registers(w, 4 * Lanes * K, lane, K, wr);
  const int64_t warp = (int64_t(blockIdx.x) * blockDim.x + threadIdx.x) / 32;
  const int64_t warps = int64_t(gridDim.x) * blockDim.x / 32;
  // Every thread of a warp takes the same trips through the loop: the shuffles need them all.
  for (int64_t base = warp * kRowsPerWarp; base < rows; base += warps * kRowsPerWarp) {
    const int64_t r = base + slot;
    Float4 v{{0.f, 0.f, 0.f, 0.f}};
    if (r < rows) v = load4(x + r * (4 * Lanes) + 4 * lane);
    float sum[kMaxTaps];
#pragma unroll
    for (int t = 0; t < kMaxTaps; ++t)
      sum[t] = v.v[0] * wr[0][t] + v.v[1] * wr[1][t] + v.v[2] * wr[2][t] + v.v[3] * wr[3][t];
#pragma unroll
    for (int offset = Lanes / 2; offset > 0; offset /= 2)
#pragma unroll
      for (int t = 0; t < kMaxTaps; ++t) sum[t] += __shfl_xor_sync(0xffffffffu, sum[t], offset, Lanes);
    // After the butterfly every lane holds every sum: lane l writes taps l, l + Lanes, ...
#pragma unroll
    for (int t = 0; t < kMaxTaps; ++t)
      if (r < rows && t < K && t % Lanes == lane) taps[t * rows + r] = sum[t];
  }
}

// Launches nhwc_taps_kernel where the shape allows (channels 4 x a power of two up to 128, at most
// 3 x 3 taps, 16-byte aligned input); returns false elsewhere.
bool nhwc_taps(const Context& ctx, const float* x, const float* w, int64_t rows, int channels, int K, float* taps) {
  if (!own_tap_kernels() || channels % 4 != 0 || K > kMaxTaps || !quad_aligned(rows * channels, x)) return false;
  const int lanes = channels / 4;
  const int64_t threads = 256, blocks = std::min<int64_t>((rows * lanes + threads - 1) / threads, 2048);
  auto stream = static_cast<cudaStream_t>(ctx.stream());
  switch (lanes) {
#define STREHL_TAPS_CASE(L) \
  case L:                   \
    nhwc_taps_kernel<L><<<unsigned(blocks), unsigned(threads), sizeof(float) * channels * K, stream>>>(x, w, rows, K, \
                                                                                                      taps); \
    break;
    STREHL_TAPS_CASE(1)
    STREHL_TAPS_CASE(2)
    STREHL_TAPS_CASE(4)
    STREHL_TAPS_CASE(8)
    STREHL_TAPS_CASE(16)
    STREHL_TAPS_CASE(32)
#undef STREHL_TAPS_CASE
    default:
      return false;
  }
  STREHL_LAUNCH_CHECK();
  return true;
}

// The NHWC backward's dx[r C + c] = sum_t S[t rows + r] w[c K + t]: one thread per four channels of a
// row (a 16-byte store), their weights in registers, the row's K shifted gradients read by all the
// row's threads (cuBLAS's kernel for this product: 100 us at batch 256, ncu, H100).
__global__ void nhwc_tap_input_grad_kernel(const float* __restrict__ shifted, const float* __restrict__ w,
                                           int64_t rows, int channels, int K, float* __restrict__ dx) {
  const int quads = channels / 4;
  const int64_t first = int64_t(blockIdx.x) * blockDim.x + threadIdx.x, step = int64_t(gridDim.x) * blockDim.x;
  // The stride is a multiple of quads, so a thread keeps its four channels on every trip.
  const int q = int(first % quads);
  float wr[4][kMaxTaps];
  load_weights_to_registers(w, channels * K, q, K, wr);
  for (int64_t i = first; i < rows * quads; i += step) {
    const int64_t r = i / quads;
    Float4 out{{0.f, 0.f, 0.f, 0.f}};
#pragma unroll
    for (int t = 0; t < kMaxTaps; ++t) {
      if (t >= K) break;
      const float s = shifted[t * rows + r];
#pragma unroll
      for (int j = 0; j < 4; ++j) out.v[j] += s * wr[j][t];
    }
    store4(dx + r * channels + 4 * q, out);
  }
}

bool nhwc_tap_input_grad(const Context& ctx, const float* shifted, const float* w, int64_t rows, int channels, int K,
                         float* dx) {
  if (!own_tap_kernels() || channels % 4 != 0 || channels > kMaxStagedChannels || K > kMaxTaps ||
      !quad_aligned(rows * channels, dx))
    return false;
  const int quads = channels / 4;
  // At most about 2048 blocks of 256 threads, each thread taking several rows for its one weight
  // load; a whole number of quads' blocks, so that the grid's stride keeps a thread's q.
  const int64_t threads = 256, wanted = (rows * quads + threads - 1) / threads;
  const int64_t blocks = std::max<int64_t>(1, std::min<int64_t>(wanted, 2048) / quads) * quads;
  nhwc_tap_input_grad_kernel<<<unsigned(blocks), unsigned(threads), sizeof(float) * channels * K,
                               static_cast<cudaStream_t>(ctx.stream())>>>(shifted, w, rows, channels, K, dx);
  STREHL_LAUNCH_CHECK();
  return true;
}

// The NHWC backward's weight gradient, pass 1: block k takes rows [k rpb, (k + 1) rpb); thread
// (lane, q) accumulates x[r, 4q .. 4q + 3] S[t, r] for its rows r = lane, lane + lanes, ... (16-byte
// loads of x, the row's K shifted gradients shared by its threads), then the block adds its lanes'
// sums per (channel, tap) in lane order into partials[(c K + t) chunks + k]. Fixed order: deterministic.
constexpr int kWeightGradThreads = 256;
__global__ void nhwc_tap_weight_grad_partials_kernel(const float* __restrict__ x, const float* __restrict__ shifted,
                                                     int64_t rows, int channels, int K, int rpb,
                                                     float* __restrict__ partials) {
  const int quads = channels / 4, lanes = kWeightGradThreads / quads, CK = channels * K;
  const int q = threadIdx.x % quads, lane = threadIdx.x / quads, k = blockIdx.x, chunks = gridDim.x;
  float acc[4][kMaxTaps] = {};
  if (lane < lanes) {
    const int64_t first = int64_t(k) * rpb, last = min(rows, first + rpb);
    for (int64_t r = first + lane; r < last; r += lanes) {
      const Float4 v = load4(x + r * channels + 4 * q);
#pragma unroll
      for (int t = 0; t < kMaxTaps; ++t) {
        if (t >= K) break;
        const float s = shifted[t * rows + r];
#pragma unroll
        for (int j = 0; j < 4; ++j) acc[j][t] += v.v[j] * s;
      }
    }
  }
  __shared__ float sums[4 * kWeightGradThreads * kMaxTaps];  // lanes x C x K at most
  if (lane < lanes)
#pragma unroll
    for (int j = 0; j < 4; ++j)
#pragma unroll
      for (int t = 0; t < kMaxTaps; ++t)
        if (t < K) sums[lane * CK + (4 * q + j) * K + t] = acc[j][t];
  __syncthreads();
  for (int e = threadIdx.x; e < CK; e += kWeightGradThreads) {
    float total = 0.f;
    for (int l = 0; l < lanes; ++l) total += sums[l * CK + e];
    partials[int64_t(e) * chunks + k] = total;
  }
}

bool nhwc_tap_weight_grad(const Context& ctx, const float* x, const float* shifted, int64_t rows, int channels, int K,
                          float* dw) {
  if (!own_tap_kernels() || channels % 4 != 0 || channels > 4 * kWeightGradThreads || K > kMaxTaps ||
      !quad_aligned(rows * channels, x))
    return false;
  const int lanes = kWeightGradThreads / (channels / 4);
  // About 512 blocks at any batch (a whole number of lanes' rows each): the chunks depend on the shape only.
  const int64_t wanted = (rows + 511) / 512;
  const int64_t rpb = std::max<int64_t>(lanes, (wanted + lanes - 1) / lanes * lanes);
  const int64_t chunks = (rows + rpb - 1) / rpb;
  STREHL_REQUIRE(rpb < (int64_t(1) << 31) && chunks < (int64_t(1) << 31), "tap convolution: ", rows,
                 " rows are too many for the weight gradient");
  const int CK = channels * K;
  float* partials = static_cast<float*>(ctx.scratch(sizeof(float) * std::size_t(chunks) * CK));
  auto stream = static_cast<cudaStream_t>(ctx.stream());
  nhwc_tap_weight_grad_partials_kernel<<<unsigned(chunks), kWeightGradThreads, 0, stream>>>(
      x, shifted, rows, channels, K, int(rpb), partials);
  STREHL_LAUNCH_CHECK();
  accumulate_partial_sums(ctx, partials, CK, int(chunks), dw);  // pass 2, in order
  return true;
}
}  // namespace
#else  // built without CUDA there is no GPU context: the GEMMs below serve every call
namespace {
bool nhwc_taps(const Context&, const float*, const float*, int64_t, int, int, float*) { return false; }
bool nhwc_tap_input_grad(const Context&, const float*, const float*, int64_t, int, int, float*) { return false; }
bool nhwc_tap_weight_grad(const Context&, const float*, const float*, int64_t, int, int, float*) { return false; }
}  // namespace
#endif

void tap_conv_forward(const Context& ctx, const TapGeometry& g, const float* x, const float* w, const float* bias,
                      float* taps, float* y) {
  const int K = g.kernel * g.kernel, hw = g.h * g.w, oh = g.out_h(), ow = g.out_w();
  const int rows = g.n * hw;
  if (g.channels_last) {  // T (n hw x K) = X^T * W^T, X being column-major C x (n hw)
    if (!(ctx.on_gpu() && nhwc_taps(ctx, x, w, rows, g.channels, K, taps)))
      (g.tf32 ? gemm_tf32 : gemm)(ctx, Transpose::yes, Transpose::yes, rows, K, g.channels, 1.f, x, g.channels, w, K,
                                  0.f, taps, rows);
  } else  // T_n (hw x K, column-major) = X_n (hw x C) * W^T, W being column-major K x C (w[c, t] at c K + t).
    gemm_batched(ctx, Transpose::no, Transpose::yes, hw, K, g.channels, 1.f, x, hw, int64_t(g.channels) * hw, w, K, 0,
                 0.f, taps, hw, int64_t(K) * hw, g.n);
  // T[n, t, p] at n sample + t tap + p
  const int64_t sample = g.channels_last ? hw : int64_t(K) * hw, tap = g.channels_last ? rows : hw;
  const int k = g.kernel, pad = g.padding, h = g.h, wd = g.w;
  const bool has_bias = bias != nullptr;
  // 32-bit index arithmetic (rows is an int): 64-bit divisions dominated these passes.
  for_each(ctx, int64_t(g.n) * oh * ow, [=] STREHL_HD(int64_t e) {
    const int i = int(e), ox = i % ow, oy = i / ow % oh, n = i / (oh * ow);
    const float* t = taps + n * sample;
    float sum = has_bias ? bias[0] : 0.f;
    for (int ky = 0; ky < k; ++ky) {
      const int iy = oy - pad + ky;
      if (iy < 0 || iy >= h) continue;
      for (int kx = 0; kx < k; ++kx) {
        const int ix = ox - pad + kx;
        if (ix >= 0 && ix < wd) sum += t[int64_t(ky * k + kx) * tap + iy * wd + ix];
      }
    }
    y[e] = sum;
  });
}

void tap_conv_backward(const Context& ctx, const TapGeometry& g, const float* x, const float* w, const float* dy,
                       float* shifted, float* partials, float* dw, float* dx) {
  if (!dw && !dx) return;
  const int K = g.kernel * g.kernel, hw = g.h * g.w, oh = g.out_h(), ow = g.out_w();
  const int k = g.kernel, pad = g.padding, wd = g.w, rows = g.n * hw;
  const bool last = g.channels_last;
  STREHL_REQUIRE(g.taps_count() < (int64_t(1) << 31), "tap convolution: ", g.taps_count(),
                 " shifted gradients (batch ", g.n, ") exceed 2^31");
  for_each(ctx, g.taps_count(), [=] STREHL_HD(int64_t e) {  // e over S in its layout (32-bit arithmetic)
    const int i = int(e), p = i % hw;
    const int t = last ? i / rows : i / hw % K;
    const int n = last ? i % rows / hw : i / (K * hw);
    const int oy = p / wd + pad - t / k, ox = p % wd + pad - t % k;
    shifted[e] = oy >= 0 && oy < oh && ox >= 0 && ox < ow ? dy[int64_t(n) * oh * ow + oy * ow + ox] : 0.f;
  });
  if (last) {
    // dX (C x n hw) = W^T * S^T;  dw (K x C) += S^T * X^T
    if (dx && !(ctx.on_gpu() && nhwc_tap_input_grad(ctx, shifted, w, rows, g.channels, K, dx)))
      (g.tf32 ? gemm_tf32 : gemm)(ctx, Transpose::yes, Transpose::yes, g.channels, rows, K, 1.f, w, K, shifted, rows,
                                  0.f, dx, g.channels);
    if (dw && !(ctx.on_gpu() && nhwc_tap_weight_grad(ctx, x, shifted, rows, g.channels, K, dw)))
      (g.tf32 ? gemm_tf32 : gemm)(ctx, Transpose::yes, Transpose::yes, K, g.channels, rows, 1.f, shifted, rows, x,
                                  g.channels, 1.f, dw, K);
    return;
  }
  const int64_t x_stride = int64_t(g.channels) * hw, s_stride = int64_t(K) * hw;
  // dX_n (hw x C) = S_n (hw x K) * W (K x C)
  if (dx)
    gemm_batched(ctx, Transpose::no, Transpose::no, hw, g.channels, K, 1.f, shifted, hw, s_stride, w, K, 0, 0.f, dx,
                 hw, x_stride, g.n);
  if (!dw) return;
  // P_n (K x C) = S_n^T (K x hw) * X_n (hw x C), then dw += sum_n P_n in order
  gemm_batched(ctx, Transpose::yes, Transpose::no, K, g.channels, hw, 1.f, shifted, hw, s_stride, x, hw, x_stride, 0.f,
               partials, K, int64_t(K) * g.channels, g.n);
  const int samples = g.n;
  const int64_t per_sample = int64_t(K) * g.channels;
  for_each(ctx, per_sample, [=] STREHL_HD(int64_t j) {
    float sum = 0.f;
    for (int n = 0; n < samples; ++n) sum += partials[n * per_sample + j];
    dw[j] += sum;
  });
}

void flipped_channel_weights(const Context& ctx, int K, int C, int k, int channel, const float* w, float* out) {
  const int taps = k * k;
  for_each(ctx, int64_t(K) * taps, [=] STREHL_HD(int64_t i) {
    const int t = int(i % taps), o = int(i / taps);
    out[i] = w[(int64_t(o) * C + channel) * taps + (taps - 1 - t)];
  });
}

}  // namespace strehl::nn
