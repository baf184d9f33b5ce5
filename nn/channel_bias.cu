#include "nn/channel_bias.h"

#include <algorithm>

#include "engine/core/env_switch.h"
#include "engine/core/gemm.h"
#include "kernels/float4_access.h"
#include "kernels/launch.h"
#if defined(__CUDACC__)
#include <cub/block/block_reduce.cuh>
#endif

namespace strehl::nn {

template <bool Relu>
STREHL_HD inline float biased(float v, float b) {
  return Relu ? (v + b > 0.f ? v + b : 0.f) : v + b;
}

template <bool Relu>
void bias_pass(const Context& ctx, Tensor y, const float* bias, bool channels_last) {
  float* out = y.data;
  const int channels = y.dims.c;
  const int64_t plane = y.dims.plane(), count = y.dims.count();
  const bool has_bias = bias != nullptr;
  // 32-bit index arithmetic where the count allows, and in NCHW four consecutive elements (one
  // channel) per thread: a 64-bit division per element made these passes compute-bound.
  const bool narrow = count < (int64_t(1) << 31);
  if (channels_last && channels % 4 == 0 && narrow && quad_aligned(count, out)) {  // 4 channels of a pixel
    for_each(ctx, count / 4, [=] STREHL_HD(int64_t q) {
      const int c = int(q * 4) % channels;
      float* p = out + q * 4;
      Float4 v = load4(p);
      for (int k = 0; k < 4; ++k) v.v[k] = biased<Relu>(v.v[k], has_bias ? bias[c + k] : 0.f);
      store4(p, v);
    });
    return;
  }
  if (channels_last) {
    for_each(ctx, count, [=] STREHL_HD(int64_t i) {
      const int64_t c = narrow ? int(i) % channels : i % channels;
      out[i] = biased<Relu>(out[i], has_bias ? bias[c] : 0.f);
    });
    return;
  }
  if (plane % 4 == 0 && narrow && quad_aligned(count, out)) {  // 4 pixels of a channel
    const int quads_per_plane = int(plane / 4);
    for_each(ctx, count / 4, [=] STREHL_HD(int64_t q) {
      const int j = int(q);
      const float b = has_bias ? bias[(j / quads_per_plane) % channels] : 0.f;
      float* p = out + int64_t(j) * 4;
      Float4 v = load4(p);
      for (int k = 0; k < 4; ++k) v.v[k] = biased<Relu>(v.v[k], b);
      store4(p, v);
    });
    return;
  }
  for_each(ctx, count, [=] STREHL_HD(int64_t i) { out[i] = biased<Relu>(out[i], has_bias ? bias[i / plane % channels] : 0.f); });
}

void add_channel_bias(const Context& ctx, Tensor y, const float* bias, bool channels_last) {
  bias_pass<false>(ctx, y, bias, channels_last);
}

void add_channel_bias_relu(const Context& ctx, Tensor y, const float* bias, bool channels_last) {
  bias_pass<true>(ctx, y, bias, channels_last);
}

bool fused_relu_passes() {
  static const bool on = env_switch(kFusedReluPasses);
  return on;
}

void accumulate_channel_sums_channels_last(const Context& ctx, ConstTensor dy, const float* ones, float* db) {
  const int rows = int(dy.dims.count() / dy.dims.c);
  gemm(ctx, Transpose::no, Transpose::no, dy.dims.c, 1, rows, 1.f, dy.data, dy.dims.c, ones, rows, 1.f, db, dy.dims.c);
}

#if defined(__CUDACC__)
namespace {
constexpr int kSumThreads = 256;
using SumReduce = cub::BlockReduce<float, kSumThreads>;

// dy masked by ReLU's output y (y > 0) when Relu; then written to dz.
template <bool Relu>
__device__ inline float relu_masked(const float* dy, const float* y, float* dz, int64_t i) {
  if (!Relu) return dy[i];
  const float v = y[i] > 0.f ? dy[i] : 0.f;
  dz[i] = v;
  return v;
}

// Pass 1: block (k, c) sums channel c over samples [k spb, (k + 1) spb): each thread a strided share
// of every plane (four independent accumulators keep loads in flight), then a block reduction.
// With Relu the values summed (and written to dz) are dy masked by ReLU's output y.
template <bool Relu>
__global__ void channel_partials_kernel(const float* dy, const float* y, float* dz, int n, int channels, int plane,
                                        int spb, float* partials) {
  dependent_kernel_prologue();
  const int k = blockIdx.x, c = blockIdx.y, chunks = gridDim.x;
  float acc[4] = {0.f, 0.f, 0.f, 0.f};
  const int last = min(n, (k + 1) * spb);
  for (int b = k * spb; b < last; ++b) {
    const int64_t base = (int64_t(b) * channels + c) * plane;
    int i = threadIdx.x;
    for (; i + 3 * kSumThreads < plane; i += 4 * kSumThreads)
      for (int q = 0; q < 4; ++q) acc[q] += relu_masked<Relu>(dy, y, dz, base + i + q * kSumThreads);
    for (; i < plane; i += kSumThreads) acc[0] += relu_masked<Relu>(dy, y, dz, base + i);
  }
  __shared__ typename SumReduce::TempStorage temp;
  const float total = SumReduce(temp).Sum((acc[0] + acc[1]) + (acc[2] + acc[3]));
  if (threadIdx.x == 0) partials[int64_t(c) * chunks + k] = total;
}

// Pass 1, NHWC (rows x channels, channels = 4 quads): block k masks and sums rows [k rpb, (k + 1) rpb);
// thread t takes quad t % quads of rows t / quads, t / quads + lanes, ... (16-byte loads, coalesced
// along the row), then the lanes' sums are added per channel in lane order.
__global__ void relu_channel_partials_nhwc_kernel(const float* dy, const float* y, float* dz, int64_t rows,
                                                  int channels, int rpb, float* partials) {
  dependent_kernel_prologue();
  const int quads = channels / 4, lanes = kSumThreads / quads, k = blockIdx.x, chunks = gridDim.x;
  const int q = threadIdx.x % quads, lane = threadIdx.x / quads;
  float acc[4] = {0.f, 0.f, 0.f, 0.f};
  if (lane < lanes) {
    const int64_t first = int64_t(k) * rpb, last = min(rows, first + rpb);
    for (int64_t r = first + lane; r < last; r += lanes) {
      const int64_t i = r * channels + 4 * q;
      const Float4 g = load4(dy + i), out = load4(y + i);
      Float4 v;
      for (int j = 0; j < 4; ++j) {
        v.v[j] = out.v[j] > 0.f ? g.v[j] : 0.f;
        acc[j] += v.v[j];
      }
      store4(dz + i, v);
    }
  }
  __shared__ float sums[kSumThreads * 4];
  if (lane < lanes)
    for (int j = 0; j < 4; ++j) sums[lane * channels + 4 * q + j] = acc[j];
  __syncthreads();
  for (int c = threadIdx.x; c < channels; c += kSumThreads) {
    float total = 0.f;
    for (int l = 0; l < lanes; ++l) total += sums[l * channels + c];
    partials[int64_t(c) * chunks + k] = total;
  }
}

// Pass 2: block e adds its chunks' partial sums, in a fixed order, to out[e].
__global__ void partial_totals_kernel(const float* partials, int chunks, float* out) {
  dependent_kernel_prologue();
  const int e = blockIdx.x;
  float acc = 0.f;
  for (int i = threadIdx.x; i < chunks; i += kSumThreads) acc += partials[int64_t(e) * chunks + i];
  __shared__ typename SumReduce::TempStorage temp;
  const float total = SumReduce(temp).Sum(acc);
  if (threadIdx.x == 0) out[e] += total;
}

// NCHW on the GPU: passes 1 and 2; with y and dz, dy masked by ReLU's output on the way (into dz).
void gpu_channel_sums(const Context& ctx, ConstTensor dy, const float* y, float* dz, float* db) {
  const Dims d = dy.dims;
  // Enough blocks to fill the card however few the channels (the SAC heads' single one): each
  // block about 8192 elements, whole samples, so the order of the additions is fixed.
  STREHL_REQUIRE(d.plane() < (int64_t(1) << 31), "channel sums: a plane of ", d.plane(), " elements is too large");
  const int plane = int(d.plane());
  const int spb = std::max(1, std::min(d.n, (8192 + plane - 1) / plane)), chunks = (d.n + spb - 1) / spb;
  float* partials = static_cast<float*>(ctx.scratch(sizeof(float) * std::size_t(chunks) * d.c));
  auto stream = static_cast<cudaStream_t>(ctx.stream());
  const dim3 grid(chunks, d.c);
  launch_dependent(y ? channel_partials_kernel<true> : channel_partials_kernel<false>, grid, dim3(kSumThreads), 0, stream,
                   dy.data, y, dz, d.n, d.c, plane, spb, partials);
  accumulate_partial_sums(ctx, partials, d.c, chunks, db);
}
}  // namespace
#endif

void accumulate_partial_sums(const Context& ctx, const float* partials, int entries, int chunks, float* out) {
  if (entries <= 0) return;
#if defined(__CUDACC__)
  launch_dependent(partial_totals_kernel, dim3(entries), dim3(kSumThreads), 0, static_cast<cudaStream_t>(ctx.stream()),
                   partials, chunks, out);
#else
  fail("internal: a GPU launch from a translation unit compiled without CUDA");
#endif
}

bool relu_gradient_with_channel_sums(const Context& ctx, ConstTensor y, ConstTensor dy, Tensor dz, float* db,
                                     bool channels_last) {
  STREHL_REQUIRE(y.dims == dy.dims && y.dims == dz.dims, "ReLU backward with bias sums: shapes ", y.dims.str(), ", ",
                 dy.dims.str(), " and ", dz.dims.str(), " differ");
  const Dims d = dy.dims;
  if (!ctx.on_gpu() || d.count() == 0 || !fused_relu_passes()) return false;
#if defined(__CUDACC__)
  if (!channels_last) {
    gpu_channel_sums(ctx, dy, y.data, dz.data, db);
    return true;
  }
  if (d.c % 4 != 0 || d.c > kSumThreads * 4 || !quad_aligned(d.count(), y.data, dy.data, dz.data)) return false;
  // Blocks of about 16384 elements (a whole number of lanes' rows), whole rows: a fixed order.
  const int lanes = kSumThreads / (d.c / 4);
  const int64_t rows = d.count() / d.c;
  const int rpb = std::max(lanes, (16384 / d.c) / lanes * lanes);
  const int64_t chunks = (rows + rpb - 1) / rpb;
  STREHL_REQUIRE(chunks < (int64_t(1) << 31), "ReLU backward with bias sums: ", rows, " rows are too many");
  float* partials = static_cast<float*>(ctx.scratch(sizeof(float) * std::size_t(chunks) * d.c));
  auto stream = static_cast<cudaStream_t>(ctx.stream());
  launch_dependent(relu_channel_partials_nhwc_kernel, dim3(unsigned(chunks)), dim3(kSumThreads), 0, stream, dy.data, y.data,
                   dz.data, rows, d.c, rpb, partials);
  accumulate_partial_sums(ctx, partials, d.c, int(chunks), db);
  return true;
#else
  fail("internal: a GPU launch from a translation unit compiled without CUDA");
#endif
}

void accumulate_channel_sums(const Context& ctx, ConstTensor dy, float* db) {
  const Dims d = dy.dims;
  if (d.count() == 0) return;
  if (ctx.on_gpu()) {
#if defined(__CUDACC__)
    gpu_channel_sums(ctx, dy, nullptr, nullptr, db);
#else
    fail("internal: a GPU launch from a translation unit compiled without CUDA");
#endif
    return;
  }
  const int64_t plane = d.plane();
#pragma omp parallel for schedule(static) if (d.c > 1)
  for (int c = 0; c < d.c; ++c) {
    double sum = 0;
    for (int n = 0; n < d.n; ++n) {
      const float* p = dy.data + (int64_t(n) * d.c + c) * plane;
      for (int64_t i = 0; i < plane; ++i) sum += p[i];
    }
    db[c] += float(sum);
  }
}

}  // namespace strehl::nn
