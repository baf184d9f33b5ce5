#include "nn/im2col.h"

#include "engine/core/env_switch.h"
#include "kernels/launch.h"
#include "nn/col2im_taps.h"

namespace strehl::nn {

// im2col on the GPU for a kh x kw = KH x KW kernel, a thread per (channel, column) as below, that loads all its taps'
// values before it transforms and stores any: its loads are then in flight together, where the runtime-sized loop
// below waited for each load in turn (its stores might alias the next load), 5-7 us a U-Net level at batch 1 (H100
// timeline, forty-seventh session). The same values.
template <int KH, int KW, class T>
void im2col_fixed_taps(const Context& ctx, const ConvGeometry& geo, const float* image, T* columns, const ChannelTransform& f) {
  const int oh = geo.out_h(), ow = geo.out_w(), total_cols = int(geo.columns());
  for_each(ctx, int64_t(geo.c) * total_cols, [=] STREHL_HD(int64_t e) {
    const int i = int(e), col = i % total_cols, c = i / total_cols;
    const int x = col % ow, rest = col / ow, y = rest % oh, n = rest / oh;
    const float* in = image + (int64_t(n) * geo.c + c) * geo.h * geo.w;
    float v[KH * KW];
    bool inside[KH * KW];
#pragma unroll
    for (int ky = 0; ky < KH; ++ky)
#pragma unroll
      for (int kx = 0; kx < KW; ++kx) {
        const int iy = y * geo.stride - geo.padding + ky, ix = x * geo.stride - geo.padding + kx;
        inside[ky * KW + kx] = iy >= 0 && iy < geo.h && ix >= 0 && ix < geo.w;
        v[ky * KW + kx] = inside[ky * KW + kx] ? in[iy * geo.w + ix] : 0.f;
      }
    T* out = columns + int64_t(c) * KH * KW * total_cols + col;
    const ChannelTransform::OfChannel fc = f.channel(c);
#pragma unroll
    for (int t = 0; t < KH * KW; ++t) store_as(out[int64_t(t) * total_cols], inside[t] ? fc(v[t]) : 0.f);
  });
}

template <class T>
void im2col_into(const Context& ctx, const ConvGeometry& g, const float* image, T* columns, const ChannelTransform& input) {
  const int oh = g.out_h(), ow = g.out_w();
  const int64_t cols = g.columns();
  const ConvGeometry geo = g;
  const ChannelTransform f = input;
  static const bool fixed_taps = env_switch(kIm2colFixedTaps);
  if (ctx.on_gpu() && fixed_taps && g.kh == 4 && g.kw == 4 && g.rows() * cols < (int64_t(1) << 31)) {
    im2col_fixed_taps<4, 4>(ctx, g, image, columns, input);  // the U-Net's levels
    return;
  }
  if (ctx.on_gpu() && g.rows() * cols < (int64_t(1) << 31)) {
    // One thread per (channel, column): it writes that channel's kh x kw rows of its column, so a warp's
    // stores are consecutive, and pays the index divisions once for all its taps. (The per-line form
    // below left the U-Net's first layer at batch 1 with 2048 threads each writing 32 strided values, 14
    // us, ncu; one thread per column entry paid eight divisions an entry and took 11 us for the policy's
    // 64-channel layer, thirty-fifth session's H100 timeline.)
    const int total_cols = int(cols), taps = geo.kh * geo.kw;
    for_each(ctx, int64_t(geo.c) * cols, [=] STREHL_HD(int64_t e) {
      const int i = int(e), col = i % total_cols, c = i / total_cols;
      const int x = col % ow, rest = col / ow, y = rest % oh, n = rest / oh;
      const float* in = image + (int64_t(n) * geo.c + c) * geo.h * geo.w;
      T* out = columns + int64_t(c) * taps * total_cols + col;
      const ChannelTransform::OfChannel fc = f.channel(c);
      for (int ky = 0; ky < geo.kh; ++ky) {
        const int iy = y * geo.stride - geo.padding + ky;
        const bool row_inside = iy >= 0 && iy < geo.h;
        for (int kx = 0; kx < geo.kw; ++kx, out += total_cols) {
          const int ix = x * geo.stride - geo.padding + kx;
          store_as(*out, row_inside && ix >= 0 && ix < geo.w ? fc(in[iy * geo.w + ix]) : 0.f);
        }
      }
    });
    return;
  }
  // CPU (and huge GPU products): one work item per (row, image, output row): the index arithmetic is paid once per ow outputs
  // (the cost of a per-element loop was its divisions), the inner loop walks x contiguously.
  const int64_t lines = g.rows() * g.n * oh;
  for_each(ctx, lines, [=] STREHL_HD(int64_t i) {
    const int y = int(i % oh), n = int(i / oh % geo.n);
    const int64_t row = i / (int64_t(oh) * geo.n);
    const int kx = int(row % geo.kw), ky = int(row / geo.kw % geo.kh), c = int(row / (geo.kw * geo.kh));
    const int iy = y * geo.stride - geo.padding + ky;
    T* out = columns + row * cols + (int64_t(n) * oh + y) * ow;
    if (iy < 0 || iy >= geo.h) {
      for (int x = 0; x < ow; ++x) store_as(out[x], 0.f);
      return;
    }
    const float* in = image + ((int64_t(n) * geo.c + c) * geo.h + iy) * geo.w;
    for (int x = 0; x < ow; ++x) {
      const int ix = x * geo.stride - geo.padding + kx;
      store_as(out[x], ix >= 0 && ix < geo.w ? f(c, in[ix]) : 0.f);
    }
  });
}

void im2col(const Context& ctx, const ConvGeometry& g, const float* image, float* columns,
            const ChannelTransform& input) {
  im2col_into(ctx, g, image, columns, input);
}

void im2col(const Context& ctx, const ConvGeometry& g, const float* image, bfloat16_bits* columns,
            const ChannelTransform& input) {
  im2col_into(ctx, g, image, columns, input);
}

namespace {
// col2im's image pixel e, with the index arithmetic in Index: int where the sizes allow (the 64-bit
// divisions made the U-Net's col2im at batch 1 take 7-14 us for a few hundred thousand pixels; ncu, H100).
template <class Index>
struct Col2imPixel {
  ConvGeometry geo;
  Index oh, ow, cols;
  const float* columns;
  float* image;
  ChannelTransform f;
  STREHL_HD void operator()(int64_t e) const {
    const Index i = Index(e), w = geo.w, h = geo.h, ch = geo.c;
    const Index ix = i % w, rest = i / w, iy = rest % h, c = rest / h % ch, n = rest / h / ch;
    image[e] = f(int(c), col2im_tap_sum<Index>(geo, oh, ow, cols, StoredColumns{columns}, n, c, iy, ix));
  }
};
}  // namespace

void col2im(const Context& ctx, const ConvGeometry& g, const float* columns, float* image,
            const ChannelTransform& output) {
  const int oh = g.out_h(), ow = g.out_w();
  const int64_t cols = g.columns(), count = int64_t(g.n) * g.c * g.h * g.w;
  if (count < (int64_t(1) << 31) && g.rows() * cols < (int64_t(1) << 31))
    for_each(ctx, count, Col2imPixel<int>{g, oh, ow, int(cols), columns, image, output});
  else
    for_each(ctx, count, Col2imPixel<int64_t>{g, oh, ow, cols, columns, image, output});
}

void nchw_to_cnhw(const Context& ctx, int n, int c, int64_t plane, const float* in, float* out) {
  for_each(ctx, int64_t(n) * c * plane, [=] STREHL_HD(int64_t i) {
    int64_t p = i % plane, ch = i / plane % c, b = i / (plane * c);
    out[(ch * n + b) * plane + p] = in[i];
  });
}

void cnhw_to_nchw(const Context& ctx, int n, int c, int64_t plane, const float* in, float* out) {
  for_each(ctx, int64_t(n) * c * plane, [=] STREHL_HD(int64_t i) {
    int64_t p = i % plane, ch = i / plane % c, b = i / (plane * c);
    out[i] = in[(ch * n + b) * plane + p];
  });
}

}  // namespace strehl::nn
