// A GEMM's right-hand operand x (k rows x n columns, column index fastest) described by where its values come
// from, so that a kernel can gather each value as it reads it instead of reading a matrix another kernel wrote:
// - Im2colOperand: a convolution's columns, im2col(image) with a ChannelTransform on each value read
//   (im2col.h's layout: row (c, ky, kx), column (n, oy, ox), zero in the padding);
// - ConcatOperand: a transposed convolution's input in the U-Net's fused forward, the channels of a then those
//   of b, each through its transform, laid out CNHW (concat.h).
// The streamed product (streamed_gemm.h) takes both, which saves the U-Net's deep levels their im2col and concat
// kernels (STREHL_STREAMED_GATHER_IM2COL, on, and _CONCAT, off: it measured slower; env_switch.h). Each value is the one the stored
// operand holds (the same arithmetic), so the sums are the same bits. The concat kernel reads its values this way.
// Host and device: the CPU tests read the operands value by value against im2col() and the concat.
#pragma once
#include <cstdint>

#include "kernels/fast_divmod.h"
#include "nn/channel_transform.h"
#include "nn/im2col.h"

namespace strehl::nn {

// The divisions by the geometry's sizes are multiply-highs (fast_divmod.h): a kernel that gathers pays them for every
// value it stages. Columns and rows below 2^31 (the callers check).
struct Im2colOperand {
  ConvGeometry geo{};
  const float* image = nullptr;  // n x c x h x w
  ChannelTransform f{};

  Im2colOperand() = default;
  Im2colOperand(const ConvGeometry& g, const float* im, const ChannelTransform& t)
      : geo(g), image(im), f(t), taps_(g.kh * g.kw), kw_(g.kw), oh_(g.out_h()), ow_(g.out_w()) {}
  int64_t rows() const { return geo.rows(); }
  int64_t columns() const { return geo.columns(); }

  STREHL_TRANSFORM_HD float operator()(int row, int col) const {
    int c, tap, ky, kx, x, rest, y, n;
    taps_.divmod(row, c, tap);
    kw_.divmod(tap, ky, kx);
    ow_.divmod(col, rest, x);
    oh_.divmod(rest, n, y);
    const int iy = y * geo.stride - geo.padding + ky, ix = x * geo.stride - geo.padding + kx;
    if (iy < 0 || iy >= geo.h || ix < 0 || ix >= geo.w) return 0.f;
    return f(c, image[((int64_t(n) * geo.c + c) * geo.h + iy) * geo.w + ix]);
  }

 private:
  FastDivmod taps_, kw_, oh_, ow_;
};

struct ConcatOperand {
  int n = 0;          // samples
  int plane = 0;      // pixels a sample
  const float* a = nullptr;  // n x ca x plane
  int ca = 0;
  ChannelTransform ta{};
  const float* b = nullptr;  // n x cb x plane; null when cb is 0
  int cb = 0;
  ChannelTransform tb{};

  ConcatOperand() = default;
  ConcatOperand(int samples, int pixels, const float* a_values, int a_channels, const ChannelTransform& a_transform,
                const float* b_values, int b_channels, const ChannelTransform& b_transform)
      : n(samples), plane(pixels), a(a_values), ca(a_channels), ta(a_transform), b(b_values), cb(b_channels),
        tb(b_transform), plane_(pixels) {}
  int64_t rows() const { return ca + cb; }
  int64_t columns() const { return int64_t(n) * plane; }

  STREHL_TRANSFORM_HD float operator()(int row, int col) const {
    int sample, p;
    plane_.divmod(col, sample, p);
    return row < ca ? ta(row, a[(int64_t(sample) * ca + row) * plane + p])
                    : tb(row - ca, b[(int64_t(sample) * cb + row - ca) * plane + p]);
  }

 private:
  FastDivmod plane_;
};

}  // namespace strehl::nn
