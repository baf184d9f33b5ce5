#include "nn/tap_convolution.h"

#include "engine/core/gemm.h"
#include "kernels/launch.h"

namespace strehl::nn {

void tap_conv_forward(const Context& ctx, const TapGeometry& g, const float* x, const float* w, const float* bias,
                      float* taps, float* y) {
  const int K = g.kernel * g.kernel, hw = g.h * g.w, oh = g.out_h(), ow = g.out_w();
  const int rows = g.n * hw;
  if (g.channels_last)  // T (n hw x K) = X^T * W^T, X being column-major C x (n hw)
    gemm(ctx, Transpose::yes, Transpose::yes, rows, K, g.channels, 1.f, x, g.channels, w, K, 0.f, taps, rows);
  else  // T_n (hw x K, column-major) = X_n (hw x C) * W^T, W being column-major K x C (w[c, t] at c K + t).
    gemm_batched(ctx, Transpose::no, Transpose::yes, hw, K, g.channels, 1.f, x, hw, int64_t(g.channels) * hw, w, K, 0,
                 0.f, taps, hw, int64_t(K) * hw, g.n);
  // T[n, t, p] at n sample + t tap + p
  const int64_t sample = g.channels_last ? hw : int64_t(K) * hw, tap = g.channels_last ? rows : hw;
  const int k = g.kernel, pad = g.padding, h = g.h, wd = g.w;
  const bool has_bias = bias != nullptr;
  for_each(ctx, int64_t(g.n) * oh * ow, [=] STREHL_HD(int64_t i) {
    const int ox = int(i % ow), oy = int(i / ow % oh);
    const int64_t n = i / (int64_t(oh) * ow);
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
    y[i] = sum;
  });
}

void tap_conv_backward(const Context& ctx, const TapGeometry& g, const float* x, const float* w, const float* dy,
                       float* shifted, float* partials, float* dw, float* dx) {
  if (!dw && !dx) return;
  const int K = g.kernel * g.kernel, hw = g.h * g.w, oh = g.out_h(), ow = g.out_w();
  const int k = g.kernel, pad = g.padding, wd = g.w, rows = g.n * hw;
  const bool last = g.channels_last;
  for_each(ctx, g.taps_count(), [=] STREHL_HD(int64_t i) {  // i over S in its layout
    const int p = int(i % hw);
    const int t = int(last ? i / rows : i / hw % K);
    const int64_t n = last ? i % rows / hw : i / (int64_t(K) * hw);
    const int oy = p / wd + pad - t / k, ox = p % wd + pad - t % k;
    shifted[i] = oy >= 0 && oy < oh && ox >= 0 && ox < ow ? dy[n * oh * ow + oy * ow + ox] : 0.f;
  });
  if (last) {
    // dX (C x n hw) = W^T * S^T;  dw (K x C) += S^T * X^T
    if (dx) gemm(ctx, Transpose::yes, Transpose::yes, g.channels, rows, K, 1.f, w, K, shifted, rows, 0.f, dx, g.channels);
    if (dw) gemm(ctx, Transpose::yes, Transpose::yes, K, g.channels, rows, 1.f, shifted, rows, x, g.channels, 1.f, dw, K);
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
