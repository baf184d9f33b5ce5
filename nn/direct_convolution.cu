#include "nn/direct_convolution.h"

#include "kernels/launch.h"

namespace strehl::nn {

namespace {
constexpr int kTile = 8;     // a block's output tile: kTile x kTile pixels of one sample, one thread each
constexpr int kOutputs = 8;  // output channels per block (registers per thread); 1 for one-channel layers
constexpr int kChunk = 8;    // input channels staged in shared memory at a time

// The shared-memory patch of one chunk: the input pixels under a tile's taps.
STREHL_HD inline int patch_side(int kernel, int stride) { return (kTile - 1) * stride + kernel; }
STREHL_HD inline int patch_floats(int kernel, int stride) {
  const int side = patch_side(kernel, stride);
  return (kChunk * side * side + 3) / 4 * 4;  // the weights that follow start 16-byte aligned
}

// x's strides in (channel, row, column) and the offset of sample n.
struct InputStrides {
  int64_t c, y, x, n;
  STREHL_HD explicit InputStrides(const DirectConvGeometry& g)
      : c(g.channels_last ? 1 : int64_t(g.h) * g.w),
        y(g.channels_last ? int64_t(g.w) * g.channels : g.w),
        x(g.channels_last ? g.channels : 1),
        n(int64_t(g.channels) * g.h * g.w) {}
};

// Bias, ReLU and the store of output (n, o, oy, ox) in the layout of x.
STREHL_HD inline void store_output(const DirectConvGeometry& g, int oh, int ow, const float* bias, bool relu, int n,
                                   int o, int oy, int ox, float sum, float* y) {
  float r = sum + (bias ? bias[o] : 0.f);
  if (relu) r = r > 0.f ? r : 0.f;
  const int64_t at = g.channels_last ? ((int64_t(n) * oh + oy) * ow + ox) * g.out_channels + o
                                     : ((int64_t(n) * g.out_channels + o) * oh + oy) * ow + ox;
  y[at] = r;
}

// The CPU's loop body, output i = (n, o, oy, ox) in NCHW order: the sum over c, then ky, then kx (the
// GPU's order; the padding's taps add 0 there and are skipped here: the same value).
struct DirectConvOutput {
  DirectConvGeometry g;
  int oh, ow;  // g.out_h(), g.out_w() (host functions)
  const float* x;
  const float* w;
  const float* bias;
  bool relu;
  float* y;

  STREHL_HD void operator()(int64_t i) const {
    const int ox = int(i % ow), oy = int(i / ow % oh), o = int(i / (int64_t(ow) * oh) % g.out_channels);
    const int n = int(i / (int64_t(ow) * oh * g.out_channels));
    const InputStrides s(g);
    const int k = g.kernel, iy0 = oy * g.stride - g.padding, ix0 = ox * g.stride - g.padding;
    float sum = 0.f;
    for (int c = 0; c < g.channels; ++c) {
      const float* xc = x + n * s.n + c * s.c;
      const float* wc = w + (int64_t(o) * g.channels + c) * k * k;
      for (int ky = 0; ky < k; ++ky) {
        const int iy = iy0 + ky;
        if (iy < 0 || iy >= g.h) continue;
        for (int kx = 0; kx < k; ++kx) {
          const int ix = ix0 + kx;
          if (ix >= 0 && ix < g.w) sum += wc[ky * k + kx] * xc[iy * s.y + ix * s.x];
        }
      }
    }
    store_output(g, oh, ow, bias, relu, n, o, oy, ox, sum, y);
  }
};

#if defined(__CUDACC__)
// Block (tile, group of Outputs output channels, sample): each thread one output pixel of the tile.
// Per chunk of input channels the block stages the tile's input patch (zero outside the image) and the
// group's weights, laid out [channel][tap][output] so that a thread reads its 8 weights of a tap as two
// 16-byte broadcasts, then every thread adds Outputs x kChunk x k x k products from shared memory.
// Kernel: compile time where it is 3 (the taps unroll), else 0 (g.kernel). Outputs: 8, or 1 for a layer
// of one output channel (the policy's heads).
template <int Kernel, int Outputs>
__global__ void __launch_bounds__(kTile* kTile)
    direct_conv_kernel(DirectConvGeometry g, int oh, int ow, int tiles_x, const float* __restrict__ x,
                       const float* __restrict__ w, const float* __restrict__ bias, bool relu, float* __restrict__ y) {
  extern __shared__ float4 shared4[];
  dependent_kernel_prologue();
  float* patch = reinterpret_cast<float*>(shared4);
  const int k = Kernel > 0 ? Kernel : g.kernel, taps = k * k;
  const int side = patch_side(k, g.stride), plane = side * side;
  float* weights = patch + patch_floats(k, g.stride);
  const int t = threadIdx.x, ty = t / kTile, tx = t % kTile;
  const int tile_y = int(blockIdx.x) / tiles_x, tile_x = int(blockIdx.x) % tiles_x;
  const int oy = tile_y * kTile + ty, ox = tile_x * kTile + tx, o0 = int(blockIdx.y) * Outputs, n = int(blockIdx.z);
  const int iy0 = tile_y * kTile * g.stride - g.padding, ix0 = tile_x * kTile * g.stride - g.padding;
  const InputStrides s(g);
  const float* xn = x + n * s.n;
  float acc[Outputs] = {};
  for (int c0 = 0; c0 < g.channels; c0 += kChunk) {
    const int chunk = g.channels - c0 < kChunk ? g.channels - c0 : kChunk;
    for (int i = t; i < chunk * plane; i += kTile * kTile) {
      const int cl = i / plane, py = i % plane / side, px = i % side, iy = iy0 + py, ix = ix0 + px;
      patch[i] = iy >= 0 && iy < g.h && ix >= 0 && ix < g.w ? xn[(c0 + cl) * s.c + iy * s.y + ix * s.x] : 0.f;
    }
    for (int i = t; i < chunk * taps * Outputs; i += kTile * kTile) {
      const int j = i % Outputs, tap = i / Outputs % taps, cl = i / (Outputs * taps), o = o0 + j;
      weights[i] = o < g.out_channels ? w[(int64_t(o) * g.channels + c0 + cl) * taps + tap] : 0.f;
    }
    __syncthreads();
#pragma unroll
    for (int cl = 0; cl < kChunk; ++cl) {
      if (cl >= chunk) break;
      const float* pc = patch + cl * plane + ty * g.stride * side + tx * g.stride;
      const float* wc = weights + cl * taps * Outputs;
#pragma unroll
      for (int ky = 0; ky < k; ++ky)
#pragma unroll
        for (int kx = 0; kx < k; ++kx) {
          const float v = pc[ky * side + kx];
          if constexpr (Outputs == 8) {
            const float4* w4 = reinterpret_cast<const float4*>(wc) + (ky * k + kx) * 2;
            const float4 a = w4[0], b = w4[1];
            acc[0] += a.x * v, acc[1] += a.y * v, acc[2] += a.z * v, acc[3] += a.w * v;
            acc[4] += b.x * v, acc[5] += b.y * v, acc[6] += b.z * v, acc[7] += b.w * v;
          } else {
            static_assert(Outputs == 1, "8 or 1 outputs a block");
            acc[0] += wc[ky * k + kx] * v;
          }
        }
    }
    __syncthreads();
  }
  if (oy >= oh || ox >= ow) return;
#pragma unroll
  for (int j = 0; j < Outputs; ++j)
    if (o0 + j < g.out_channels) store_output(g, oh, ow, bias, relu, n, o0 + j, oy, ox, acc[j], y);
}
#endif
}  // namespace

void direct_conv_forward(const Context& ctx, const DirectConvGeometry& g, const float* x, const float* w,
                         const float* bias, bool relu, float* y) {
  STREHL_REQUIRE(g.n >= 1 && g.channels >= 1 && g.out_channels >= 1 && g.kernel >= 1 && g.stride >= 1 &&
                     g.padding >= 0 && g.out_h() >= 1 && g.out_w() >= 1,
                 "direct convolution: input ", g.n, " x ", g.channels, " x ", g.h, " x ", g.w, ", ", g.out_channels,
                 " outputs, kernel ", g.kernel, ", stride ", g.stride, ", padding ", g.padding, " is not a convolution");
  const int oh = g.out_h(), ow = g.out_w();
  if (ctx.on_gpu()) {
#if defined(__CUDACC__)
    const int tiles_x = (ow + kTile - 1) / kTile, tiles = tiles_x * ((oh + kTile - 1) / kTile);
    const int outputs = g.out_channels == 1 ? 1 : kOutputs, groups = (g.out_channels + outputs - 1) / outputs;
    const size_t shared_bytes =
        sizeof(float) * (patch_floats(g.kernel, g.stride) + kChunk * g.kernel * g.kernel * outputs);
    STREHL_REQUIRE(g.n < 65536 && groups < 65536 && shared_bytes <= 48 * 1024, "direct convolution: ", g.n,
                   " samples x ", g.out_channels, " outputs, kernel ", g.kernel, ", stride ", g.stride,
                   " do not fit its grid or its 48 KB of shared memory");
    const dim3 blocks{unsigned(tiles), unsigned(groups), unsigned(g.n)};
    auto stream = static_cast<cudaStream_t>(ctx.stream());
    auto launch = [&](auto kernel) {
      launch_dependent(kernel, blocks, dim3(kTile * kTile), shared_bytes, stream, g, oh, ow, tiles_x, x, w, bias, relu, y);
    };
    if (g.kernel == 3)
      outputs == 1 ? launch(direct_conv_kernel<3, 1>) : launch(direct_conv_kernel<3, kOutputs>);
    else
      outputs == 1 ? launch(direct_conv_kernel<0, 1>) : launch(direct_conv_kernel<0, kOutputs>);
#else
    fail("internal: a GPU launch from a translation unit compiled without CUDA");
#endif
    return;
  }
  for_each(ctx, int64_t(g.n) * g.out_channels * oh * ow, DirectConvOutput{g, oh, ow, x, w, bias, relu, y});
}

}  // namespace strehl::nn
