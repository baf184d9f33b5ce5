#include "nn/direct_convolution.h"

#include "kernels/launch.h"

namespace strehl::nn {

namespace {
constexpr int kOutputsPerThread = 4;

// Output i: pixel (n, oy, ox) fastest, so that a warp reads neighbouring input pixels and the same
// weights (one broadcast load), then the group of kOutputsPerThread output channels.
struct DirectConvOutputs {
  DirectConvGeometry g;
  int oh, ow;  // g.out_h(), g.out_w() (host functions)
  const float* x;
  const float* w;
  const float* bias;
  bool relu;
  float* y;

  STREHL_HD void operator()(int64_t i) const {
    const int k = g.kernel;
    const int64_t pixels = int64_t(g.n) * oh * ow;
    const int64_t pixel = i % pixels;
    const int o0 = int(i / pixels) * kOutputsPerThread;
    const int ox = int(pixel % ow), oy = int(pixel / ow % oh), n = int(pixel / (int64_t(ow) * oh));
    // strides of x in (channel, row, column)
    const int64_t sc = g.channels_last ? 1 : int64_t(g.h) * g.w;
    const int64_t sy = g.channels_last ? int64_t(g.w) * g.channels : g.w;
    const int64_t sx = g.channels_last ? g.channels : 1;
    const float* xn = x + int64_t(n) * g.channels * g.h * g.w;
    const int per_output = g.channels * k * k;
    const int outputs = g.out_channels - o0 < kOutputsPerThread ? g.out_channels - o0 : kOutputsPerThread;
    float acc[kOutputsPerThread] = {};
    for (int c = 0; c < g.channels; ++c)
      for (int ky = 0; ky < k; ++ky) {
        const int iy = oy * g.stride - g.padding + ky;
        if (iy < 0 || iy >= g.h) continue;
        for (int kx = 0; kx < k; ++kx) {
          const int ix = ox * g.stride - g.padding + kx;
          if (ix < 0 || ix >= g.w) continue;
          const float v = xn[c * sc + iy * sy + ix * sx];
          const float* wt = w + int64_t(o0) * per_output + (c * k + ky) * k + kx;
          for (int j = 0; j < kOutputsPerThread; ++j)
            if (j < outputs) acc[j] += wt[int64_t(j) * per_output] * v;
        }
      }
    for (int j = 0; j < outputs; ++j) {
      const int o = o0 + j;
      float r = acc[j] + (bias ? bias[o] : 0.f);
      if (relu) r = r > 0.f ? r : 0.f;
      const int64_t at = g.channels_last ? ((int64_t(n) * oh + oy) * ow + ox) * g.out_channels + o
                                         : ((int64_t(n) * g.out_channels + o) * oh + oy) * ow + ox;
      y[at] = r;
    }
  }
};
}  // namespace

void direct_conv_forward(const Context& ctx, const DirectConvGeometry& g, const float* x, const float* w,
                         const float* bias, bool relu, float* y) {
  STREHL_REQUIRE(g.n >= 1 && g.channels >= 1 && g.out_channels >= 1 && g.kernel >= 1 && g.stride >= 1 &&
                     g.padding >= 0 && g.out_h() >= 1 && g.out_w() >= 1,
                 "direct convolution: input ", g.n, " x ", g.channels, " x ", g.h, " x ", g.w, ", ", g.out_channels,
                 " outputs, kernel ", g.kernel, ", stride ", g.stride, ", padding ", g.padding, " is not a convolution");
  const int64_t groups = (g.out_channels + kOutputsPerThread - 1) / kOutputsPerThread;
  const int64_t count = int64_t(g.n) * g.out_h() * g.out_w() * groups;
  const DirectConvOutputs f{g, g.out_h(), g.out_w(), x, w, bias, relu, y};
  if (ctx.on_gpu()) {
#if defined(__CUDACC__)
    // Small blocks: a batch-1 layer is a few hundred of them, so that every SM gets some.
    constexpr int threads = 64;
    const int64_t blocks = (count + threads - 1) / threads;
    STREHL_REQUIRE(blocks < (int64_t(1) << 31), "direct convolution: ", count, " outputs are too many");
    for_each_kernel<<<unsigned(blocks), threads, 0, static_cast<cudaStream_t>(ctx.stream())>>>(count, f);
    STREHL_LAUNCH_CHECK();
#else
    fail("internal: a GPU launch from a translation unit compiled without CUDA");
#endif
    return;
  }
  for_each(ctx, count, f);
}

}  // namespace strehl::nn
