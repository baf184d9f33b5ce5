#include "nn/shifted_weight_gradient.h"

#include <algorithm>

#include "engine/core/error.h"
#include "engine/core/gemm.h"
#include "kernels/launch.h"
#if defined(__CUDACC__)
#include <cuda_runtime.h>

#include "engine/core/cuda_check.h"
#endif

namespace strehl::nn {
namespace {

int default_splits(const Context& ctx) {
#if defined(__CUDACC__)
  if (ctx.on_gpu()) {
    static const int sms = [] {
      int device = 0, value = 0;
      STREHL_CUDA_CHECK(cudaGetDevice(&device));
      STREHL_CUDA_CHECK(cudaDeviceGetAttribute(&value, cudaDevAttrMultiProcessorCount, device));
      return value;
    }();
    return 2 * sms;  // a 64 x 64 product per chunk: about two blocks an SM
  }
#endif
  (void)ctx;
  return 1;
}

}  // namespace

void pad_channel_major(const Context& ctx, const float* src, int n, int c, int h, int w, int padding, int64_t guard,
                       int64_t row, float* dst) {
  const int hp = h + 2 * padding, wp = w + 2 * padding;
  const int64_t plane = int64_t(hp) * wp, summed = plane * n;
  for_each(ctx, int64_t(c) * row, [=] STREHL_HD(int64_t i) {
    const int64_t ch = i / row, r = i % row - guard;
    float v = 0.f;
    if (r >= 0 && r < summed) {
      const int64_t image = r / plane, at = r % plane;
      const int y = int(at / wp) - padding, x = int(at % wp) - padding;
      if (y >= 0 && y < h && x >= 0 && x < w) v = src[((image * c + ch) * h + y) * w + x];
    }
    dst[i] = v;
  });
}

void shifted_weight_gradient(const Context& ctx, const ShiftedWgradGeometry& g, const float* x, const float* dy,
                             float* dw, int splits) {
  STREHL_REQUIRE(g.n >= 1 && g.c >= 1 && g.k >= 1 && g.h >= 1 && g.w >= 1 && g.kernel >= 1 && g.kernel % 2 == 1 &&
                     2 * g.padding == g.kernel - 1,
                 "shifted weight gradient: ", g.n, " x ", g.c, " x ", g.h, " x ", g.w, " -> ", g.k, " channels, kernel ",
                 g.kernel, ", padding ", g.padding, ": needs an odd kernel with 'same' padding (kernel - 1) / 2");
  const int64_t summed = g.summed();
  const int S = int(std::max<int64_t>(1, std::min<int64_t>(splits > 0 ? splits : default_splits(ctx), summed)));
  const int64_t chunk = (summed + S - 1) / S, padded = chunk * S;
  const int64_t guard = int64_t(g.padding) * g.wp() + g.padding, row = padded + 2 * guard;
  const int taps = g.kernel * g.kernel, C = g.c, K = g.k;
  // Scratch: xp (C x row), dyp (K x padded), partials (taps x S x K x C).
  const size_t xp_floats = size_t(C) * size_t(row), dyp_floats = size_t(K) * size_t(padded);
  const size_t partial_floats = size_t(taps) * S * K * C;
  float* xp = static_cast<float*>(ctx.scratch(sizeof(float) * (xp_floats + dyp_floats + partial_floats)));
  float* dyp = xp + xp_floats;
  float* partials = dyp + dyp_floats;
  pad_channel_major(ctx, x, g.n, C, g.h, g.w, g.padding, guard, row, xp);
  pad_channel_major(ctx, dy, g.n, K, g.h, g.w, g.padding, 0, padded, dyp);
  // Tap (ky, kx): partial_b (C x K column-major, i.e. K x C row-major) = xp_shifted_b (chunk x C)^T dyp_b (chunk x K).
  for (int t = 0; t < taps; ++t) {
    const int64_t shift = int64_t(t / g.kernel - g.padding) * g.wp() + (t % g.kernel - g.padding);
    gemm_batched(ctx, Transpose::yes, Transpose::no, C, K, int(chunk), 1.f, xp + guard + shift, int(row), chunk, dyp,
                 int(padded), chunk, 0.f, partials + int64_t(t) * S * K * C, C, int64_t(K) * C, S);
  }
  // dw[k, c, ky, kx] += the chunks' partials, in chunk order.
  for_each(ctx, int64_t(K) * C * taps, [=] STREHL_HD(int64_t i) {
    const int64_t kc = i / taps;
    const int t = int(i % taps);
    const float* p = partials + int64_t(t) * S * K * C + kc;
    float sum = 0.f;
    for (int b = 0; b < S; ++b) sum += p[int64_t(b) * K * C];
    dw[i] += sum;
  });
}

}  // namespace strehl::nn
