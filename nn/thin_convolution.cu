#include "nn/thin_convolution.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "kernels/launch.h"

namespace strehl::nn {

namespace {
constexpr int kStrip = 4;                              // consecutive pixels of one row a thread sums
constexpr int kGroup = ThinConvGeometry::kOutputGroup;  // output channels a thread sums
constexpr int kForwardBand = 8;                        // output rows of a forward block
constexpr int kGradientBand = 4;                       // rows a weight-gradient block stages at a time
constexpr int kGradientSplits = 2;                     // weight-gradient blocks (row ranges) per sample
constexpr int kGradientBlocks = 512;                   // about 4 blocks an SM: samples a block sums follow from it
constexpr int kMaxThreads = 512;

// A staged input row: columns -1 .. w (zero outside the image) and two spare, so rows start 16-byte aligned.
STREHL_HD inline int patch_stride(int w) { return w + 4; }
// The rows of one weight-gradient split: a multiple of kGradientBand.
STREHL_HD inline int split_rows(int h) {
  const int half = (h + kGradientSplits - 1) / kGradientSplits;
  return (half + kGradientBand - 1) / kGradientBand * kGradientBand;
}
STREHL_HD inline float finish(float sum, float bias, bool relu) {
  const float r = sum + bias;
  return relu && !(r > 0.f) ? 0.f : r;
}
// x[n, c, iy, ix], 0 outside the image
STREHL_HD inline float input_at(const ThinConvGeometry& g, const float* xn, int c, int iy, int ix) {
  return iy >= 0 && iy < g.h && ix >= 0 && ix < g.w ? xn[(int64_t(c) * g.h + iy) * g.w + ix] : 0.f;
}

// The forward's CPU twin, output i = (n, k, y, x) in NCHW order: the GPU's sum, term by term.
struct ThinForwardOutput {
  ThinConvGeometry g;
  const float* x;
  const float* w;
  const float* bias;
  bool relu;
  float* y;
  STREHL_HD void operator()(int64_t i) const {
    const int px = int(i % g.w), py = int(i / g.w % g.h), k = int(i / (int64_t(g.w) * g.h) % g.out_channels);
    const int64_t n = i / (int64_t(g.w) * g.h * g.out_channels);
    const float* xn = x + n * g.channels * g.h * g.w;
    float sum = 0.f;
    for (int c = 0; c < g.channels; ++c)
      for (int ky = 0; ky < 3; ++ky)
        for (int kx = 0; kx < 3; ++kx)
          sum = fmaf(w[((int64_t(k) * g.channels + c) * 3 + ky) * 3 + kx], input_at(g, xn, c, py + ky - 1, px + kx - 1),
                     sum);
    y[i] = finish(sum, bias ? bias[k] : 0.f, relu);
  }
};

// How the weight gradient is cut into blocks: (split of rows, group of samples, chunk of input channels).
struct GradientPlan {
  int chunk_channels, chunks, samples, sample_blocks;
  int64_t blocks() const { return int64_t(sample_blocks) * kGradientSplits; }  // partial sums per weight
};
GradientPlan gradient_plan(const ThinConvGeometry& g) {
  GradientPlan p{};
  p.chunk_channels = g.channels < ThinConvGeometry::kMaxChannels ? g.channels : ThinConvGeometry::kMaxChannels;
  p.chunks = (g.channels + p.chunk_channels - 1) / p.chunk_channels;
  const int64_t per_sample = int64_t(kGradientSplits) * p.chunks;
  p.samples = int(std::max<int64_t>(1, int64_t(g.n) * per_sample / kGradientBlocks));
  p.sample_blocks = (g.n + p.samples - 1) / p.samples;
  return p;
}

// The weight gradient's CPU twin, partial i = ((sample block, split), k, c, ky, kx): the block's samples,
// then the split's rows (padded to whole bands with zero gradients, as the GPU stages them), then the
// columns, in the GPU's order.
struct ThinGradientPartial {
  ThinConvGeometry g;
  GradientPlan plan;
  const float* x;
  const float* dz;
  float* partials;
  STREHL_HD void operator()(int64_t i) const {
    const int kx = int(i % 3), ky = int(i / 3 % 3), c = int(i / 9 % g.channels);
    const int k = int(i / (9 * g.channels) % g.out_channels);
    const int64_t block = i / (9 * int64_t(g.channels) * g.out_channels);
    const int first_sample = int(block / kGradientSplits) * plan.samples;
    const int end_sample = first_sample + plan.samples < g.n ? first_sample + plan.samples : g.n;
    const int rows = split_rows(g.h), first = int(block % kGradientSplits) * rows;
    float sum = 0.f;
    for (int n = first_sample; n < end_sample; ++n) {
      const float* xn = x + int64_t(n) * g.channels * g.h * g.w;
      const float* dzk = dz + (int64_t(n) * g.out_channels + k) * g.h * g.w;
      for (int row = first; row < first + rows; ++row)
        for (int col = 0; col < g.w; ++col) {
          const float d = row < g.h ? dzk[int64_t(row) * g.w + col] : 0.f;
          sum = fmaf(d, input_at(g, xn, c, row + ky - 1, col + kx - 1), sum);
        }
    }
    partials[i] = sum;
  }
};

// dw[i] += the partials of every (sample block, split), in that order.
struct AddPartials {
  int64_t count, blocks;
  const float* partials;
  float* dw;
  STREHL_HD void operator()(int64_t i) const {
    float sum = dw[i];
    for (int64_t b = 0; b < blocks; ++b) sum += partials[b * count + i];
    dw[i] = sum;
  }
};

size_t forward_shared_bytes(const ThinConvGeometry& g) {
  return sizeof(float) * (size_t(g.channels) * (kForwardBand + 2) * patch_stride(g.w) + size_t(g.channels) * 9 * g.out_channels);
}
size_t gradient_shared_bytes(const ThinConvGeometry& g, int chunk_channels) {
  return sizeof(float) * (size_t(chunk_channels) * (kGradientBand + 2) * patch_stride(g.w) +
                          size_t(g.out_channels) * kGradientBand * g.w);
}
// the threads that own weights: (group of 8 outputs, channel of the chunk, ky)
STREHL_HD inline int gradient_threads(const ThinConvGeometry& g, int chunk_channels) {
  return (g.out_channels / kGroup) * chunk_channels * 3;
}

#if defined(__CUDACC__)
// Stages input rows first - 1 .. first + band of `channels` channels from c0 of sample xn (channels x
// (band + 2) x patch_stride, zero outside the image).
__device__ void stage_patch(const ThinConvGeometry& g, const float* __restrict__ xn, int c0, int channels, int first,
                            int band, float* patch) {
  const int S = patch_stride(g.w), rows = band + 2, count = channels * rows * S;
  for (int i = threadIdx.x; i < count; i += blockDim.x) {
    const int c = i / (rows * S), r = i / S % rows, col = i % S;
    patch[i] = input_at(g, xn, c0 + c, first - 1 + r, col - 1);
  }
}

// Block (band of kForwardBand rows, sample n). Thread item (group of 8 channels, row, strip of 4
// pixels): 32 sums over the staged patch and the weights, laid out [c][tap][k] so that a thread reads
// its 8 weights of a tap as two 16-byte loads shared by the warp.
__global__ void __launch_bounds__(kMaxThreads)
    thin_forward_kernel(ThinConvGeometry g, const float* __restrict__ x, const float* __restrict__ w,
                        const float* __restrict__ bias, bool relu, float* __restrict__ y) {
  extern __shared__ float4 shared4[];
  dependent_kernel_prologue();
  const int C = g.channels, K = g.out_channels, S = patch_stride(g.w), rows = kForwardBand + 2;
  float* patch = reinterpret_cast<float*>(shared4);
  float* weights = patch + C * rows * S;  // C rows S is a multiple of 4: 16-byte aligned
  const int band0 = int(blockIdx.x) * kForwardBand;
  const int64_t n = blockIdx.y, plane = int64_t(g.h) * g.w;
  stage_patch(g, x + n * C * plane, 0, C, band0, kForwardBand, patch);
  for (int i = threadIdx.x; i < C * 9 * K; i += blockDim.x) weights[i] = w[int64_t(i % K) * C * 9 + i / K];
  __syncthreads();
  const int strips = g.w / kStrip, items = (K / kGroup) * kForwardBand * strips;
  for (int item = threadIdx.x; item < items; item += blockDim.x) {
    const int s = item % strips, r = item / strips % kForwardBand, group = item / (strips * kForwardBand);
    const int oy = band0 + r;
    if (oy >= g.h) continue;
    float sum[kStrip][kGroup];
#pragma unroll
    for (int q = 0; q < kStrip; ++q)
#pragma unroll
      for (int j = 0; j < kGroup; ++j) sum[q][j] = 0.f;
    for (int c = 0; c < C; ++c) {
#pragma unroll
      for (int ky = 0; ky < 3; ++ky) {
        const float* p = patch + (c * rows + r + ky) * S + s * kStrip;
        const float4 a = *reinterpret_cast<const float4*>(p);
        const float2 b = *reinterpret_cast<const float2*>(p + 4);
        const float v[kStrip + 2] = {a.x, a.y, a.z, a.w, b.x, b.y};
#pragma unroll
        for (int kx = 0; kx < 3; ++kx) {
          const float4* w4 = reinterpret_cast<const float4*>(weights + (c * 9 + ky * 3 + kx) * K + group * kGroup);
          const float4 w0 = w4[0], w1 = w4[1];
          const float wj[kGroup] = {w0.x, w0.y, w0.z, w0.w, w1.x, w1.y, w1.z, w1.w};
#pragma unroll
          for (int q = 0; q < kStrip; ++q)
#pragma unroll
            for (int j = 0; j < kGroup; ++j) sum[q][j] = fmaf(wj[j], v[q + kx], sum[q][j]);
        }
      }
    }
    float* out = y + (n * K + group * kGroup) * plane + int64_t(oy) * g.w + s * kStrip;
#pragma unroll
    for (int j = 0; j < kGroup; ++j) {
      const float bj = bias ? bias[group * kGroup + j] : 0.f;
      *reinterpret_cast<float4*>(out + j * plane) = make_float4(finish(sum[0][j], bj, relu), finish(sum[1][j], bj, relu),
                                                                finish(sum[2][j], bj, relu), finish(sum[3][j], bj, relu));
    }
  }
}

// Block (split of rows, group of plan.samples samples, chunk of plan.chunk_channels input channels).
// Thread (group of 8 output channels, channel c of the chunk, ky) owns dw[group, c, ky, 0..2]: 24 sums
// over the block's samples and the split's pixels, kGradientBand rows at a time, the gradient rows
// staged beside the input patch; the warp's threads share a group, so its gradient loads are broadcasts.
__global__ void __launch_bounds__(kMaxThreads)
    thin_gradient_kernel(ThinConvGeometry g, GradientPlan plan, const float* __restrict__ x,
                         const float* __restrict__ dz, float* __restrict__ partials) {
  extern __shared__ float4 shared4[];
  dependent_kernel_prologue();
  const int K = g.out_channels, S = patch_stride(g.w), rows = kGradientBand + 2, band_px = kGradientBand * g.w;
  const int c0 = int(blockIdx.z) * plan.chunk_channels;
  const int C = g.channels - c0 < plan.chunk_channels ? g.channels - c0 : plan.chunk_channels;  // this chunk's
  float* patch = reinterpret_cast<float*>(shared4);
  float* grads = patch + plan.chunk_channels * rows * S;
  const int64_t plane = int64_t(g.h) * g.w;
  const int split = int(blockIdx.x), first = split * split_rows(g.h), last = first + split_rows(g.h);
  const int first_sample = int(blockIdx.y) * plan.samples;
  const int end_sample = first_sample + plan.samples < g.n ? first_sample + plan.samples : g.n;
  const int t = threadIdx.x;
  const bool owner = t < gradient_threads(g, C);
  const int ky = t % 3, c = t / 3 % C, group = t / (3 * C);
  float sum[kGroup][3];
#pragma unroll
  for (int j = 0; j < kGroup; ++j)
#pragma unroll
    for (int kx = 0; kx < 3; ++kx) sum[j][kx] = 0.f;
  const int strips = g.w / kStrip;
  for (int n = first_sample; n < end_sample; ++n) {
    const float* xn = x + int64_t(n) * g.channels * plane;
    const float* dzn = dz + int64_t(n) * K * plane;
    for (int band0 = first; band0 < last; band0 += kGradientBand) {
      __syncthreads();  // the last band's reads are done
      stage_patch(g, xn, c0, C, band0, kGradientBand, patch);
      for (int i = t; i < K * band_px / 4; i += blockDim.x) {
        const int k = i / (band_px / 4), q = i % (band_px / 4), row = band0 + 4 * q / g.w;  // w % 4 == 0: one row
        const float4 v = row < g.h ? *reinterpret_cast<const float4*>(dzn + k * plane + int64_t(band0) * g.w + 4 * q)
                                   : make_float4(0.f, 0.f, 0.f, 0.f);
        *reinterpret_cast<float4*>(grads + k * band_px + 4 * q) = v;
      }
      __syncthreads();
      if (!owner) continue;
      for (int r = 0; r < kGradientBand; ++r)
        for (int s = 0; s < strips; ++s) {
          const float* p = patch + (c * rows + r + ky) * S + s * kStrip;
          const float4 a = *reinterpret_cast<const float4*>(p);
          const float2 b = *reinterpret_cast<const float2*>(p + 4);
          const float v[kStrip + 2] = {a.x, a.y, a.z, a.w, b.x, b.y};
#pragma unroll
          for (int j = 0; j < kGroup; ++j) {
            const float4 d =
                *reinterpret_cast<const float4*>(grads + (group * kGroup + j) * band_px + r * g.w + s * kStrip);
#pragma unroll
            for (int kx = 0; kx < 3; ++kx) {
              float e = sum[j][kx];
              e = fmaf(d.x, v[kx], e);
              e = fmaf(d.y, v[kx + 1], e);
              e = fmaf(d.z, v[kx + 2], e);
              sum[j][kx] = fmaf(d.w, v[kx + 3], e);
            }
          }
        }
    }
  }
  if (!owner) return;
  float* out = partials + (int64_t(blockIdx.y) * kGradientSplits + split) * K * g.channels * 9;
#pragma unroll
  for (int j = 0; j < kGroup; ++j)
#pragma unroll
    for (int kx = 0; kx < 3; ++kx) out[((group * kGroup + j) * g.channels + c0 + c) * 9 + ky * 3 + kx] = sum[j][kx];
}

// Dynamic shared memory past the default 48 KiB, once per kernel and process (allowed during capture).
template <class Kernel>
void allow_shared_bytes(Kernel kernel, size_t bytes) {
  if (bytes > 48 * 1024) STREHL_CUDA_CHECK(cudaFuncSetAttribute(kernel, cudaFuncAttributeMaxDynamicSharedMemorySize, int(bytes)));
}
#endif

constexpr size_t kMaxSharedBytes = 160 * 1024;

bool gradient_shape_fits(const ThinConvGeometry& g) {
  if (!(g.n >= 1 && g.channels >= 1 && g.out_channels >= kGroup && g.out_channels % kGroup == 0 &&
        g.out_channels <= 128 && g.h >= 1 && g.w >= 4 && g.w % 4 == 0 && g.w <= 64))
    return false;
  const GradientPlan p = gradient_plan(g);
  return gradient_threads(g, p.chunk_channels) <= kMaxThreads && gradient_shared_bytes(g, p.chunk_channels) <= kMaxSharedBytes;
}

void check_geometry(const ThinConvGeometry& g, bool forward) {
  STREHL_REQUIRE(forward ? g.fits() : g.weight_gradient_fits(), "thin convolution: ", g.n, " x ", g.channels, " x ",
                 g.h, " x ", g.w, " -> ", g.out_channels, " channels is not its shape (",
                 forward ? "at most " + std::to_string(ThinConvGeometry::kMaxChannels) + " input channels, " : "",
                 "outputs a multiple of ", kGroup, " up to 128, width a multiple of 4 up to 64)");
}
}  // namespace

bool ThinConvGeometry::fits() const {
  return channels <= kMaxChannels && gradient_shape_fits(*this) && forward_shared_bytes(*this) <= kMaxSharedBytes;
}

bool ThinConvGeometry::weight_gradient_fits() const { return gradient_shape_fits(*this); }

int64_t ThinConvGeometry::partials_count() const {
  return gradient_plan(*this).blocks() * out_channels * channels * 9;
}

void thin_conv_forward(const Context& ctx, const ThinConvGeometry& g, const float* x, const float* w,
                       const float* bias, bool relu, float* y) {
  check_geometry(g, true);
  if (ctx.on_gpu()) {
#if defined(__CUDACC__)
    const size_t bytes = forward_shared_bytes(g);
    static const bool allowed = (allow_shared_bytes(thin_forward_kernel, kMaxSharedBytes), true);
    (void)allowed;
    const int items = (g.out_channels / kGroup) * kForwardBand * (g.w / kStrip);
    const int threads = std::min(kMaxThreads, ((items + 1) / 2 + 31) / 32 * 32);
    STREHL_REQUIRE(g.n < 65536, "thin convolution: a batch of ", g.n, " is over the grid's 65535");
    const dim3 blocks{unsigned((g.h + kForwardBand - 1) / kForwardBand), unsigned(g.n)};
    launch_dependent(thin_forward_kernel, blocks, dim3(threads), bytes, static_cast<cudaStream_t>(ctx.stream()), g, x, w,
                     bias, relu, y);
#else
    fail("internal: a GPU launch from a translation unit compiled without CUDA");
#endif
    return;
  }
  for_each(ctx, int64_t(g.n) * g.out_channels * g.h * g.w, ThinForwardOutput{g, x, w, bias, relu, y});
}

void thin_conv_weight_gradient(const Context& ctx, const ThinConvGeometry& g, const float* x, const float* dz,
                               float* partials, float* dw) {
  check_geometry(g, false);
  const GradientPlan plan = gradient_plan(g);
  if (ctx.on_gpu()) {
#if defined(__CUDACC__)
    static const bool allowed = (allow_shared_bytes(thin_gradient_kernel, kMaxSharedBytes), true);
    (void)allowed;
    STREHL_REQUIRE(plan.sample_blocks < 65536 && plan.chunks < 65536, "thin convolution: ", g.n, " samples x ",
                   g.channels, " channels are over its grid");
    const int threads = (gradient_threads(g, plan.chunk_channels) + 31) / 32 * 32;
    launch_dependent(thin_gradient_kernel, dim3(kGradientSplits, unsigned(plan.sample_blocks), unsigned(plan.chunks)),
                     dim3(threads), gradient_shared_bytes(g, plan.chunk_channels), static_cast<cudaStream_t>(ctx.stream()),
                     g, plan, x, dz, partials);
#else
    fail("internal: a GPU launch from a translation unit compiled without CUDA");
#endif
  } else {
    for_each(ctx, g.partials_count(), ThinGradientPartial{g, plan, x, dz, partials});
  }
  const int64_t count = int64_t(g.out_channels) * g.channels * 9;
  for_each(ctx, count, AddPartials{count, plan.blocks(), partials, dw});
}

}  // namespace strehl::nn
