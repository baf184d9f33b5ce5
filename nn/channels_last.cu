#include "nn/channels_last.h"

#include "kernels/launch.h"

namespace strehl::nn {

void nchw_to_nhwc(const Context& ctx, Dims d, const float* in, float* out) {
  const int64_t plane = d.plane();
  const int c = d.c;
  // Written in order (coalesced stores), read with stride `plane`.
  for_each(ctx, d.count(), [=] STREHL_HD(int64_t i) {
    const int ch = int(i % c);
    const int64_t pixel = i / c, n = pixel / plane, p = pixel % plane;
    out[i] = in[(n * c + ch) * plane + p];
  });
}

void nhwc_to_nchw(const Context& ctx, Dims d, const float* in, float* out) {
  const int64_t plane = d.plane();
  const int c = d.c;
  for_each(ctx, d.count(), [=] STREHL_HD(int64_t i) {
    const int64_t p = i % plane, nc = i / plane, n = nc / c;
    const int ch = int(nc % c);
    out[i] = in[(n * plane + p) * c + ch];
  });
}

void kcrs_to_krsc(const Context& ctx, int k, int c, int r, int s, const float* in, float* out) {
  const int rs = r * s;
  for_each(ctx, int64_t(k) * c * rs, [=] STREHL_HD(int64_t i) {  // i over KRSC
    const int ch = int(i % c), tap = int(i / c % rs), o = int(i / (int64_t(c) * rs));
    out[i] = in[(int64_t(o) * c + ch) * rs + tap];
  });
}

void add_krsc_to_kcrs(const Context& ctx, int k, int c, int r, int s, const float* in, float* out) {
  const int rs = r * s;
  for_each(ctx, int64_t(k) * c * rs, [=] STREHL_HD(int64_t i) {  // i over KCRS
    const int tap = int(i % rs), ch = int(i / rs % c), o = int(i / (int64_t(c) * rs));
    out[i] += in[(int64_t(o) * rs + tap) * c + ch];
  });
}

void fill_ones(const Context& ctx, Tensor t) {
  float* p = t.data;
  for_each(ctx, t.dims.count(), [=] STREHL_HD(int64_t i) { p[i] = 1.f; });
}

}  // namespace strehl::nn
