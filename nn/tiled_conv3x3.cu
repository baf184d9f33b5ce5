#include "nn/tiled_conv3x3.h"

#include <cmath>
#include <type_traits>

#include "engine/core/env_switch.h"
#include "kernels/launch.h"
#include "nn/channel_group_sum.h"

#if defined(__CUDACC__)
#include <cuda_pipeline.h>
#endif

namespace strehl::nn {

namespace {
using G = TiledConv3x3Geometry;
// A block's output tile: kTileRows x kTileColumns pixels. (4 x 8 tiles for the one-output head, twice its 25 blocks,
// left the path as it was on an H200: STREHL_TILED_SHORT_HEAD, fifty-third session, removed.)
constexpr int kTileColumns = 8, kTileRows = 8, kTilePixels = kTileRows * kTileColumns;
constexpr int kPatchRows = kTileRows + 2;  // the tile's input rows, one beyond each edge
// A staged row holds the tile's columns -4 .. 11 (four 16-byte copies where the image's rows are 16-byte aligned);
// the sums read -1 .. 8, which a scalar staging fills alone.
constexpr int kStagedColumns = 16, kPatchColumn0 = 4;  // column 0 of the tile is staged at kPatchColumn0
// Staged rows kPatchStride floats apart in shared memory. At 16 a half warp's 16 pixels (8 rows x 2 strips) fell in 4
// banks for their scalar reads (rows 2 apart share banks): ncu counted 3.2-way conflicts on the shared loads of a
// 64 -> 64 layer (H200, fifty-second session); at 24 they are 2-way, the float4 reads conflict-free, and the fp32 path
// took 201.5 / 201.1 us against 204.3 / 203.3 at 16 (same H200, twice; the same sums).
constexpr int kPatchStride = 24;
constexpr int kPatchPlane = kPatchRows * kPatchStride;
constexpr int kThreads = 32 * G::kChannelGroups;     // a warp for each group of input channels

// Staged weights: one row of C x 9 per output channel of the block, [k][c][ky][kx] as in the tensor (so that a row
// arrives by 16-byte copies where C x 9 is a multiple of 4), rows 4 floats apart in the banks so that the two half warps'
// reads of output channels k and k + 4 do not conflict.
STREHL_HD inline int weight_stride(int channels) {
  const int padded = (channels * 9 + 3) / 4 * 4;
  return padded % 8 == 0 ? padded + 4 : padded;
}
// Output value at `pixel` of its plane from its sum, by the epilogue e (tiled_conv3x3.h).
STREHL_HD inline float finish(const TiledEpilogue& e, float sum, int k, int pixel) {
  const float r = sum + (e.bias ? e.bias[k] : 0.f);
  if (e.tanh_scale) return tanhf(r) * e.tanh_scale[pixel];
  return e.relu && !(r > 0.f) ? 0.f : r;
}

// The CPU twin, output i = (n, k, y, x) in NCHW order: each group's sum, then the groups in order, as the GPU.
struct TiledOutput {
  G g;
  const float* x;
  const float* w;
  TiledEpilogue e;
  float* y;
  STREHL_HD void operator()(int64_t i) const {
    const int px = int(i % g.w), py = int(i / g.w % g.h), k = int(i / (int64_t(g.w) * g.h) % g.out_channels);
    const int64_t n = i / (int64_t(g.w) * g.h * g.out_channels);
    const int C = g.channels;
    const float* xn = x + n * C * g.h * g.w;
    const float total = sum_over_channel_groups(C, G::kChannelGroups, [&](int c, float sum) {
      for (int ky = 0; ky < 3; ++ky)
        for (int kx = 0; kx < 3; ++kx) {
          const int iy = py + ky - 1, ix = px + kx - 1;
          const float v = iy >= 0 && iy < g.h && ix >= 0 && ix < g.w ? xn[(int64_t(c) * g.h + iy) * g.w + ix] : 0.f;
          sum = fmaf(w[((int64_t(k) * C + c) * 3 + ky) * 3 + kx], v, sum);
        }
      return sum;
    });
    y[i] = finish(e, total, k, py * g.w + px);
  }
};

// The patch, then the weights as the sums read them, then (more than one output) the weights as they arrived.
size_t shared_floats(int channels, int outputs) {
  const size_t arrived = size_t(outputs) * weight_stride(channels);
  const size_t staged = size_t(channels) * kPatchPlane +
                        (outputs == 1 ? arrived : size_t(channels) * 9 * outputs + arrived);
  const size_t partials = size_t(G::kChannelGroups) * outputs * kTilePixels;  // reuses the staging
  return staged > partials ? staged : partials;
}

#if defined(__CUDACC__)
// Starts the asynchronous copies of the tile's patch of every input channel (zero outside the image) and of the
// group's weights, by threads first, first + stride, ...: 16 bytes a copy where the rows allow (`vector_patch`: the
// image's width a multiple of 4, so that a float4 is inside the image or outside it whole; `vector_weights`: C x 9 a
// multiple of 4), else 4 bytes a copy of only the values the sums read.
template <int Outputs>
__device__ void stage_all(const G& g, const float* xn, int iy0, int ix0, const float* wk, bool vector_patch,
                          bool vector_weights, int first, int stride, float* patch, float* weights) {
  const int64_t plane = int64_t(g.h) * g.w;
  const int C = g.channels, C9 = C * 9, ws = weight_stride(C);
  if (vector_patch) {
    constexpr int Quads = kStagedColumns / 4;
    for (int i = first; i < C * kPatchRows * Quads; i += stride) {
      const int c = i / (kPatchRows * Quads), r = i / Quads % kPatchRows, q = i % Quads;
      const int iy = iy0 + r, ix = ix0 - kPatchColumn0 + 4 * q;
      const bool inside = iy >= 0 && iy < g.h && ix >= 0 && ix < g.w;
      __pipeline_memcpy_async(patch + (c * kPatchRows + r) * kPatchStride + 4 * q,
                              inside ? xn + c * plane + iy * g.w + ix : xn, 16, inside ? 0 : 16);
    }
  } else {
    constexpr int Columns = kTileColumns + 2;  // columns -1 .. 8
    for (int i = first; i < C * kPatchRows * Columns; i += stride) {
      const int c = i / (kPatchRows * Columns), r = i / Columns % kPatchRows, col = i % Columns - 1;
      const int iy = iy0 + r, ix = ix0 + col;
      const bool inside = iy >= 0 && iy < g.h && ix >= 0 && ix < g.w;
      // outside the image: 4 bytes of zeros, nothing read
      __pipeline_memcpy_async(patch + (c * kPatchRows + r) * kPatchStride + kPatchColumn0 + col,
                              inside ? xn + c * plane + iy * g.w + ix : xn, sizeof(float), inside ? 0 : sizeof(float));
    }
  }
  if (vector_weights) {
    const int quads = C9 / 4;
    for (int i = first; i < Outputs * quads; i += stride)
      __pipeline_memcpy_async(weights + i / quads * ws + i % quads * 4, wk + int64_t(i) * 4, 16);
  } else {
    for (int i = first; i < Outputs * C9; i += stride)
      __pipeline_memcpy_async(weights + i / C9 * ws + i % C9, wk + i, sizeof(float));
  }
}

// (Loading the weights into registers and storing them in the sums' layout, without the arrival buffer and the pass
// that re-lays them, made the fp32 path 3.4 us slower on an H200, fiftieth session: each load then waits before its
// stores, where the asynchronous copies are all in flight at once.)
// Block (tile, group of Outputs output channels, sample); Outputs is kOutputGroup or 1 (the policy's heads). The
// tile's patch of every input channel and the group's weights are staged in shared memory by asynchronous copies,
// the weights then laid out [c][ky][kx][k] (more than one output), so that a lane reads its weights of a tap as one
// load shared with the lanes of its half warp. Warp `group` sums
// input channels [group * per_group, ...); lane (half, strip): LaneOutputs output channels from half * LaneOutputs,
// the LanePixels pixels of strip `strip` of the tile in row-major order.
// The block stages every channel, all copies in flight at once, then syncs.
template <int Outputs>
__global__ void __launch_bounds__(kThreads)
    tiled_conv3x3_kernel(G g, int tiles_x, bool vector_patch, bool vector_weights, bool prefetch, const float* __restrict__ x,
                         const float* __restrict__ w, const TiledEpilogue e, float* __restrict__ y) {
  constexpr int LaneOutputs = Outputs == 1 ? 1 : 4, LanePixels = Outputs > 1 ? 4 : 2;
  constexpr int Strips = kTilePixels / LanePixels, RowStrips = kTileColumns / LanePixels;  // a half warp's, a row's
  static_assert(Outputs == LaneOutputs * 32 * LanePixels / kTilePixels, "a warp covers the tile and the group");
  extern __shared__ float4 shared4[];
  const int C = g.channels, t = threadIdx.x;
  dependent_kernel_release();
  // (a dependent launch: resident while the layer before may still run; only an L2 hint for the group's weights, which
  // are read after the wait)
  if (prefetch && t == 0) prefetch_inside_to_l2(w + int64_t(blockIdx.y) * Outputs * C * 9, sizeof(float) * Outputs * C * 9);
  dependent_kernel_wait();
  float* patch = reinterpret_cast<float*>(shared4);
  float* weights = patch + C * kPatchPlane;  // a multiple of 4: 16-byte aligned
  float* arrived = Outputs == 1 ? weights : weights + C * 9 * Outputs;  // (C x 9 x 8 is a multiple of 4)
  const int tile_y = int(blockIdx.x) / tiles_x, tile_x = int(blockIdx.x) % tiles_x;
  const int k0 = int(blockIdx.y) * Outputs;
  const int64_t n = blockIdx.z, plane = int64_t(g.h) * g.w;
  const float* xn = x + n * C * plane;
  const float* wk = w + int64_t(k0) * C * 9;  // the group's KCRS weights, contiguous
  const int iy0 = tile_y * kTileRows - 1, ix0 = tile_x * kTileColumns;  // the patch's first row, the tile's first column
  const int group = t / 32, lane = t % 32, half = lane / Strips, strip = lane % Strips;
  const int row = strip / RowStrips, col0 = strip % RowStrips * LanePixels;
  const int per_group = channels_per_group(C, G::kChannelGroups);
  const int c_begin = group * per_group < C ? group * per_group : C;
  const int c_end = c_begin + per_group < C ? c_begin + per_group : C;
  float sum[LaneOutputs][LanePixels];
#pragma unroll
  for (int j = 0; j < LaneOutputs; ++j)
#pragma unroll
    for (int q = 0; q < LanePixels; ++q) sum[j][q] = 0.f;
  auto add_products = [&](int c0, int c1) {
    for (int c = c0; c < c1; ++c) {
#pragma unroll
      for (int ky = 0; ky < 3; ++ky) {
        // the lane's columns col0 - 1 .. col0 + LanePixels; p + 1 is 16-byte (LanePixels 4) or 8-byte aligned
        const float* p = patch + (c * kPatchRows + row + ky) * kPatchStride + kPatchColumn0 + col0 - 1;
        float v[LanePixels + 2];
        v[0] = p[0], v[LanePixels + 1] = p[LanePixels + 1];
        if constexpr (LanePixels == 4) {
          const float4 a = *reinterpret_cast<const float4*>(p + 1);
          v[1] = a.x, v[2] = a.y, v[3] = a.z, v[4] = a.w;
        } else {
          const float2 a = *reinterpret_cast<const float2*>(p + 1);
          v[1] = a.x, v[2] = a.y;
        }
#pragma unroll
        for (int kx = 0; kx < 3; ++kx) {
          const float* wt = weights + ((c * 3 + ky) * 3 + kx) * Outputs + half * LaneOutputs;
          float wj[LaneOutputs];
          if constexpr (LaneOutputs == 4) {
            const float4 w4 = *reinterpret_cast<const float4*>(wt);
            wj[0] = w4.x, wj[1] = w4.y, wj[2] = w4.z, wj[3] = w4.w;
          } else {
            wj[0] = wt[0];
          }
#pragma unroll
          for (int j = 0; j < LaneOutputs; ++j)
#pragma unroll
            for (int q = 0; q < LanePixels; ++q) sum[j][q] = fmaf(wj[j], v[q + kx], sum[j][q]);
        }
      }
    }
  };
  stage_all<Outputs>(g, xn, iy0, ix0, wk, vector_patch, vector_weights, t, kThreads, patch, arrived);
  __pipeline_commit();
  __pipeline_wait_prior(0);
  __syncthreads();
  if constexpr (Outputs > 1) {
    const int ws = weight_stride(C);
    for (int i = t; i < C * 9 * Outputs; i += kThreads) weights[i] = arrived[i % Outputs * ws + i / Outputs];
    __syncthreads();
  }
  add_products(c_begin, c_end);
  __syncthreads();  // every warp is done with the staging: the partial sums go there, [group][k][pixel]
  float* partials = patch;
#pragma unroll
  for (int j = 0; j < LaneOutputs; ++j)
#pragma unroll
    for (int q = 0; q < LanePixels; ++q)
      partials[(group * Outputs + half * LaneOutputs + j) * kTilePixels + strip * LanePixels + q] = sum[j][q];
  __syncthreads();
  for (int i = t; i < Outputs * kTilePixels; i += kThreads) {
    const int k = i / kTilePixels, p = i % kTilePixels;
    const int oy = tile_y * kTileRows + p / kTileColumns, ox = tile_x * kTileColumns + p % kTileColumns;
    float total = partials[i];
#pragma unroll
    for (int gr = 1; gr < G::kChannelGroups; ++gr) total += partials[gr * Outputs * kTilePixels + i];
    if (oy < g.h && ox < g.w)
      y[(n * g.out_channels + k0 + k) * plane + oy * g.w + ox] = finish(e, total, k0 + k, oy * g.w + ox);
  }
}

// The shared memory of the largest shape the kernel takes (kMaxChannels inputs: 96 KB with 8 outputs), allowed once per
// kernel (beyond 48 KB it takes the opt-in), not at every launch.
template <int Outputs>
void allow_largest_shape() {
  static const bool allowed = [] {
    const size_t bytes = sizeof(float) * shared_floats(G::kMaxChannels, Outputs);
    if (bytes > 48 * 1024)
      STREHL_CUDA_CHECK(cudaFuncSetAttribute(tiled_conv3x3_kernel<Outputs>,
                                             cudaFuncAttributeMaxDynamicSharedMemorySize, int(bytes)));
    if (env_switch(kTiledMaxShared))
      STREHL_CUDA_CHECK(cudaFuncSetAttribute(tiled_conv3x3_kernel<Outputs>,
                                             cudaFuncAttributePreferredSharedMemoryCarveout, 100));
    return true;
  }();
  (void)allowed;
}
#endif
}  // namespace

bool TiledConv3x3Geometry::fits() const {
  return n >= 1 && h >= 1 && w >= 1 && channels >= 1 && channels <= kMaxChannels &&
         (out_channels == 1 || (out_channels >= kOutputGroup && out_channels % kOutputGroup == 0));
}

void tiled_conv3x3_forward(const Context& ctx, const TiledConv3x3Geometry& g, const float* x, const float* w,
                           const TiledEpilogue& epilogue, float* y) {
  STREHL_REQUIRE(g.fits(), "tiled 3x3 convolution: input ", g.n, " x ", g.channels, " x ", g.h, " x ", g.w, " -> ",
                 g.out_channels, " channels; it takes 1 to ", G::kMaxChannels, " input channels and 1 output channel or a multiple of ",
                 G::kOutputGroup);
  if (ctx.on_gpu()) {
#if defined(__CUDACC__)
    const int outputs = g.out_channels == 1 ? 1 : G::kOutputGroup;
    const int tiles_x = (g.w + kTileColumns - 1) / kTileColumns, tiles = tiles_x * ((g.h + kTileRows - 1) / kTileRows);
    STREHL_REQUIRE(g.n < 65536, "tiled 3x3 convolution: ", g.n, " samples exceed its grid");
    const dim3 blocks{unsigned(tiles), unsigned(g.out_channels / outputs), unsigned(g.n)};
    const size_t shared_bytes = sizeof(float) * shared_floats(g.channels, outputs);
    auto stream = static_cast<cudaStream_t>(ctx.stream());
    // 16-byte copies where every sample's rows (and every group's weights) start 16-byte aligned
    const auto aligned = [](const float* p) { return reinterpret_cast<uintptr_t>(p) % 16 == 0; };
    static const bool wide = env_switch(kTiledWideCopies);
    const bool vector_patch = wide && g.w % 4 == 0 && aligned(x);
    const bool vector_weights = wide && g.channels * 9 % 4 == 0 && aligned(w);
    static const bool tiled_dependent = env_switch(kTiledDependent);
    const bool dependent = tiled_dependent || dependent_launch_enabled();
    const bool prefetch = tiled_dependent;
    auto launch = [&](auto outputs_constant) {
      constexpr int Outputs = decltype(outputs_constant)::value;
      allow_largest_shape<Outputs>();
      launch_maybe_dependent(dependent, tiled_conv3x3_kernel<Outputs>, blocks, dim3(kThreads), shared_bytes,
                             stream, g, tiles_x, vector_patch, vector_weights, prefetch, x, w, epilogue, y);
    };
    if (outputs > 1) launch(std::integral_constant<int, G::kOutputGroup>{});
    else launch(std::integral_constant<int, 1>{});
#else
    fail("internal: a GPU launch from a translation unit compiled without CUDA");
#endif
    return;
  }
  for_each(ctx, int64_t(g.n) * g.out_channels * g.h * g.w, TiledOutput{g, x, w, epilogue, y});
}

}  // namespace strehl::nn
