#include "nn/direct_convolution.h"

#include "kernels/launch.h"

// Unrolling in device code (the host compiler does not know the pragma).
#if defined(__CUDA_ARCH__)
#define STREHL_DEVICE_UNROLL _Pragma("unroll")
#else
#define STREHL_DEVICE_UNROLL
#endif

namespace strehl::nn {

namespace {
constexpr int kOutputsPerThread = 4;
// The input channels are split into this many slices, c = s, s + kSlices, ...: a batch-1 layer has
// only n oh ow x out / 4 (25,600) thread-sized outputs, too few to hide the loads' latency alone.
constexpr int kSlices = 8;
constexpr int kPixelsPerBlock = 32;  // one warp of pixels per slice (GPU block: 32 x kSlices threads)

// One slice's partial sums of output pixel `pixel` (n, oy, ox), output channels o0 .. o0 + 3: over the
// channels c = slice, slice + kSlices, ... and the k x k taps, in that order. Kernel (compile time
// where it is 3, else k) so that the tap loops unroll.
template <int Kernel>
STREHL_HD void slice_partial_sums(const DirectConvGeometry& g, int oh, int ow, const float* x, const float* w,
                                  int64_t pixel, int o0, int slice, float acc[kOutputsPerThread]) {
  const int k = Kernel > 0 ? Kernel : g.kernel;
  const int ox = int(pixel % ow), oy = int(pixel / ow % oh), n = int(pixel / (int64_t(ow) * oh));
  // strides of x in (channel, row, column)
  const int64_t sc = g.channels_last ? 1 : int64_t(g.h) * g.w;
  const int64_t sy = g.channels_last ? int64_t(g.w) * g.channels : g.w;
  const int64_t sx = g.channels_last ? g.channels : 1;
  const float* xn = x + int64_t(n) * g.channels * g.h * g.w;
  const int64_t per_output = int64_t(g.channels) * k * k;
  const int outputs = g.out_channels - o0 < kOutputsPerThread ? g.out_channels - o0 : kOutputsPerThread;
  const int iy0 = oy * g.stride - g.padding, ix0 = ox * g.stride - g.padding;
  for (int c = slice; c < g.channels; c += kSlices) {
    const float* xc = xn + c * sc;
    const float* wc = w + int64_t(o0) * per_output + int64_t(c) * k * k;
STREHL_DEVICE_UNROLL
    for (int ky = 0; ky < k; ++ky) {
      const int iy = iy0 + ky;
      if (iy < 0 || iy >= g.h) continue;
STREHL_DEVICE_UNROLL
      for (int kx = 0; kx < k; ++kx) {
        const int ix = ix0 + kx;
        if (ix < 0 || ix >= g.w) continue;
        const float v = xc[iy * sy + ix * sx];
STREHL_DEVICE_UNROLL
        for (int j = 0; j < kOutputsPerThread; ++j)
          if (j < outputs) acc[j] += wc[j * per_output + ky * k + kx] * v;
      }
    }
  }
}

// Output pixel `pixel`, channels o0 .. o0 + 3: the slices' sums (added in slice order), bias, ReLU.
STREHL_HD inline void store_outputs(const DirectConvGeometry& g, int oh, int ow, const float* bias, bool relu,
                                    int64_t pixel, int o0, const float acc[kOutputsPerThread], float* y) {
  const int ox = int(pixel % ow), oy = int(pixel / ow % oh), n = int(pixel / (int64_t(ow) * oh));
  const int outputs = g.out_channels - o0 < kOutputsPerThread ? g.out_channels - o0 : kOutputsPerThread;
  for (int j = 0; j < outputs; ++j) {
    const int o = o0 + j;
    float r = acc[j] + (bias ? bias[o] : 0.f);
    if (relu) r = r > 0.f ? r : 0.f;
    const int64_t at = g.channels_last ? ((int64_t(n) * oh + oy) * ow + ox) * g.out_channels + o
                                       : ((int64_t(n) * g.out_channels + o) * oh + oy) * ow + ox;
    y[at] = r;
  }
}

// The CPU's loop body: output i (pixel fastest, then the group of four channels), every slice in order.
struct DirectConvOutputs {
  DirectConvGeometry g;
  int oh, ow;  // g.out_h(), g.out_w() (host functions)
  const float* x;
  const float* w;
  const float* bias;
  bool relu;
  float* y;

  STREHL_HD void operator()(int64_t i) const {
    const int64_t pixels = int64_t(g.n) * oh * ow;
    const int64_t pixel = i % pixels;
    const int o0 = int(i / pixels) * kOutputsPerThread;
    float total[kOutputsPerThread] = {};
    for (int s = 0; s < kSlices; ++s) {
      float acc[kOutputsPerThread] = {};
      slice_partial_sums<0>(g, oh, ow, x, w, pixel, o0, s, acc);
      for (int j = 0; j < kOutputsPerThread; ++j) total[j] += acc[j];
    }
    store_outputs(g, oh, ow, bias, relu, pixel, o0, total, y);
  }
};

#if defined(__CUDACC__)
// Block (pixel tile, output group): thread (lane, slice) sums its slice for pixel tile * 32 + lane, the
// block adds the slices in order through shared memory (the CPU's order: the same sums).
template <int Kernel>
__global__ void direct_conv_kernel(DirectConvGeometry g, int oh, int ow, const float* __restrict__ x,
                                   const float* __restrict__ w, const float* __restrict__ bias, bool relu,
                                   float* __restrict__ y) {
  __shared__ float partial[kSlices][kOutputsPerThread][kPixelsPerBlock];
  const int lane = threadIdx.x % kPixelsPerBlock, slice = threadIdx.x / kPixelsPerBlock;
  const int64_t pixels = int64_t(g.n) * oh * ow;
  const int64_t pixel = int64_t(blockIdx.x) * kPixelsPerBlock + lane;
  const int o0 = int(blockIdx.y) * kOutputsPerThread;
  float acc[kOutputsPerThread] = {};
  if (pixel < pixels) slice_partial_sums<Kernel>(g, oh, ow, x, w, pixel, o0, slice, acc);
STREHL_DEVICE_UNROLL
  for (int j = 0; j < kOutputsPerThread; ++j) partial[slice][j][lane] = acc[j];
  __syncthreads();
  if (slice != 0 || pixel >= pixels) return;
  float total[kOutputsPerThread] = {};
  for (int s = 0; s < kSlices; ++s)
STREHL_DEVICE_UNROLL
    for (int j = 0; j < kOutputsPerThread; ++j) total[j] += partial[s][j][lane];
  store_outputs(g, oh, ow, bias, relu, pixel, o0, total, y);
}
#endif
}  // namespace

void direct_conv_forward(const Context& ctx, const DirectConvGeometry& g, const float* x, const float* w,
                         const float* bias, bool relu, float* y) {
  STREHL_REQUIRE(g.n >= 1 && g.channels >= 1 && g.out_channels >= 1 && g.kernel >= 1 && g.stride >= 1 &&
                     g.padding >= 0 && g.out_h() >= 1 && g.out_w() >= 1,
                 "direct convolution: input ", g.n, " x ", g.channels, " x ", g.h, " x ", g.w, ", ", g.out_channels,
                 " outputs, kernel ", g.kernel, ", stride ", g.stride, ", padding ", g.padding, " is not a convolution");
  const int64_t groups = (g.out_channels + kOutputsPerThread - 1) / kOutputsPerThread;
  const int64_t pixels = int64_t(g.n) * g.out_h() * g.out_w();
  if (ctx.on_gpu()) {
#if defined(__CUDACC__)
    const int64_t tiles = (pixels + kPixelsPerBlock - 1) / kPixelsPerBlock;
    STREHL_REQUIRE(tiles < (int64_t(1) << 31) && groups < 65536, "direct convolution: ", pixels, " pixels x ",
                   g.out_channels, " outputs are too many");
    const dim3 blocks{unsigned(tiles), unsigned(groups)};
    auto stream = static_cast<cudaStream_t>(ctx.stream());
    if (g.kernel == 3)
      direct_conv_kernel<3><<<blocks, kPixelsPerBlock * kSlices, 0, stream>>>(g, g.out_h(), g.out_w(), x, w, bias,
                                                                               relu, y);
    else
      direct_conv_kernel<0><<<blocks, kPixelsPerBlock * kSlices, 0, stream>>>(g, g.out_h(), g.out_w(), x, w, bias,
                                                                               relu, y);
    STREHL_LAUNCH_CHECK();
#else
    fail("internal: a GPU launch from a translation unit compiled without CUDA");
#endif
    return;
  }
  for_each(ctx, pixels * groups, DirectConvOutputs{g, g.out_h(), g.out_w(), x, w, bias, relu, y});
}

}  // namespace strehl::nn
