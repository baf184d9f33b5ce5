// A GEMM's right-hand operand x (k rows x n columns, column index fastest) described by where its values come
// from, so that a kernel can gather each value as it reads it instead of reading a matrix another kernel wrote:
// - Im2colOperand: a convolution's columns, im2col(image) with a ChannelTransform on each value read
//   (im2col.h's layout: row (c, ky, kx), column (n, oy, ox), zero in the padding);
// - ConcatOperand: a transposed convolution's input in the U-Net's fused forward, the channels of a then those
//   of b, each through its transform, laid out CNHW (concat.h). b is stored, or is the deeper level's output still
//   as its transposed convolution's columns (Col2imImage), so that no col2im kernel writes it first.
// The streamed product (streamed_gemm.h) takes both, which saves the U-Net's deep levels their im2col and concat
// kernels (STREHL_STREAMED_GATHER_IM2COL, on, and _CONCAT, off: it measured slower; env_switch.h). Each value is the one the stored
// operand holds (the same arithmetic), so the sums are the same bits. The concat kernel reads its values this way.
// Host and device: the CPU tests read the operands value by value against im2col() and the concat.
#pragma once
#include <cstdint>

#include "kernels/fast_divmod.h"
#include "nn/channel_transform.h"
#include "nn/col2im_taps.h"
#include "nn/im2col.h"
#include "nn/tensor.h"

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

  // A value in two steps, so that a kernel can have several loads in flight before it transforms any:
  // fetch() loads the image value (channel -1: the padding), finish() applies the transform.
  struct Fetched {
    float value;
    int channel;
  };
  STREHL_TRANSFORM_HD Fetched fetch(int row, int col) const {
    int c, tap, ky, kx, x, rest, y, n;
    taps_.divmod(row, c, tap);
    kw_.divmod(tap, ky, kx);
    ow_.divmod(col, rest, x);
    oh_.divmod(rest, n, y);
    const int iy = y * geo.stride - geo.padding + ky, ix = x * geo.stride - geo.padding + kx;
    if (iy < 0 || iy >= geo.h || ix < 0 || ix >= geo.w) return {0.f, -1};
    return {image[((int64_t(n) * geo.c + c) * geo.h + iy) * geo.w + ix], c};
  }
  STREHL_TRANSFORM_HD float finish(Fetched v) const { return v.channel < 0 ? 0.f : f(v.channel, v.value); }
  STREHL_TRANSFORM_HD float operator()(int row, int col) const { return finish(fetch(row, col)); }

  // Rows c KH KW .. c KH KW + KH KW - 1 of column col (channel c's taps; KH x KW must be the geometry's kernel): the
  // values operator() gives them, all KH KW image values loaded before any is transformed, and the channel's transform
  // constants read (its BatchNorm's square root taken) once. For a kernel that stages whole channels of the operand.
  template <int KH, int KW>
  STREHL_TRANSFORM_HD void channel_taps(int c, int col, float (&out)[KH * KW]) const {
    int x, rest, y, n;
    ow_.divmod(col, rest, x);
    oh_.divmod(rest, n, y);
    const float* in = image + (int64_t(n) * geo.c + c) * geo.h * geo.w;
    bool inside[KH * KW];
#if defined(__CUDA_ARCH__)
#pragma unroll
#endif
    for (int t = 0; t < KH * KW; ++t) {
      const int iy = y * geo.stride - geo.padding + t / KW, ix = x * geo.stride - geo.padding + t % KW;
      inside[t] = iy >= 0 && iy < geo.h && ix >= 0 && ix < geo.w;
      out[t] = inside[t] ? in[iy * geo.w + ix] : 0.f;
    }
    const ChannelTransform::OfChannel fc = f.channel(c);
#if defined(__CUDA_ARCH__)
#pragma unroll
#endif
    for (int t = 0; t < KH * KW; ++t) out[t] = inside[t] ? fc(out[t]) : 0.f;
  }

 private:
  FastDivmod taps_, kw_, oh_, ow_;
};

// A product's values y (size of them) as the split streamed product leaves them (streamed_gemm_unsummed()): y[i] is
// the sum over the chunks c < splits, in chunk order from 0, of values[c * size + i], as the kernel that would add
// them computes it (the same bits); with one chunk, values is y.
struct SplitSums {
  const float* values = nullptr;
  int splits = 1;
  int64_t size = 0;
  STREHL_TRANSFORM_HD float operator()(int64_t i) const {
    if (splits == 1) return values[i];
    // eight loads in flight before their adds, the adds in chunk order: the same sum as one chunk at a time
    constexpr int kBatch = 8;
    float sum = 0.f;
    int c = 0;
    for (; c + kBatch <= splits; c += kBatch) {
      float v[kBatch];
#pragma unroll
      for (int j = 0; j < kBatch; ++j) v[j] = values[(c + j) * size + i];
#pragma unroll
      for (int j = 0; j < kBatch; ++j) sum += v[j];
    }
    for (; c < splits; ++c) sum += values[c * size + i];
    return sum;
  }
};

// The image col2im(columns) would write, f on each value (im2col.h's col2im, the same sum: col2im_taps.h), read
// value by value; the columns as stored or as a split product's chunk sums. geo is the image side (the transposed
// convolution's output); columns and pixels below 2^31.
struct Col2imImage {
  ConvGeometry geo{};
  SplitSums columns{};  // geo.rows() x geo.columns()
  ChannelTransform f{};

  Col2imImage() = default;
  Col2imImage(const ConvGeometry& g, const SplitSums& cols, const ChannelTransform& t)
      : geo(g), columns(cols), f(t), oh_(g.out_h()), ow_(g.out_w()), cols_(int(g.columns())), w_(g.w) {}
  Col2imImage(const ConvGeometry& g, const float* cols, const ChannelTransform& t)
      : Col2imImage(g, SplitSums{cols, 1, g.rows() * g.columns()}, t) {}
  Dims dims() const { return {geo.n, geo.c, geo.h, geo.w}; }
  bool empty() const { return !columns.values; }

  STREHL_TRANSFORM_HD float operator()(int n, int c, int pixel) const {
    int iy, ix;
    w_.divmod(pixel, iy, ix);
    return columns.splits == 1 ? f(c, col2im_tap_sum<int>(geo, oh_, ow_, cols_, StoredColumns{columns.values}, n, c, iy, ix))
                               : f(c, col2im_tap_sum<int>(geo, oh_, ow_, cols_, columns, n, c, iy, ix));
  }

 private:
  int oh_ = 0, ow_ = 0, cols_ = 0;
  FastDivmod w_;
};

struct ConcatOperand {
  int n = 0;          // samples
  int plane = 0;      // pixels a sample
  const float* a = nullptr;  // n x ca x plane
  int ca = 0;
  ChannelTransform ta{};
  const float* b = nullptr;  // n x cb x plane; null when cb is 0 or b is b_image
  int cb = 0;
  ChannelTransform tb{};
  Col2imImage b_image{};     // b, where b is null and cb > 0

  ConcatOperand() = default;
  ConcatOperand(int samples, int pixels, const float* a_values, int a_channels, const ChannelTransform& a_transform,
                const float* b_values, int b_channels, const ChannelTransform& b_transform)
      : n(samples), plane(pixels), a(a_values), ca(a_channels), ta(a_transform), b(b_values), cb(b_channels),
        tb(b_transform), plane_(pixels) {}
  // b as the image col2im would write (b_image.dims(): n x cb x plane).
  ConcatOperand(int samples, int pixels, const float* a_values, int a_channels, const ChannelTransform& a_transform,
                const Col2imImage& b_columns, const ChannelTransform& b_transform)
      : n(samples), plane(pixels), a(a_values), ca(a_channels), ta(a_transform), cb(b_columns.geo.c), tb(b_transform),
        b_image(b_columns), plane_(pixels) {}
  int64_t rows() const { return ca + cb; }
  int64_t columns() const { return int64_t(n) * plane; }

  STREHL_TRANSFORM_HD float operator()(int row, int col) const {
    int sample, p;
    plane_.divmod(col, sample, p);
    if (row < ca) return ta(row, a[(int64_t(sample) * ca + row) * plane + p]);
    const int c = row - ca;
    return tb(c, b ? b[(int64_t(sample) * cb + c) * plane + p] : b_image(sample, c, p));
  }

 private:
  FastDivmod plane_;
};

}  // namespace strehl::nn
