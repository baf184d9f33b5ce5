// The sum col2im writes at one image pixel: the column entries of the taps that reach it. One function for col2im's
// kernel (im2col.cu) and for the kernels that read a col2im image value by value instead of reading it stored
// (gathered_operand.h's Col2imImage), so that both sum the same entries in the same order: the same bits.
// The taps that reach a pixel are found directly, output row y = (py - ky) / stride for the rows whose ky lies in
// the kernel, instead of testing every tap with a modulo: the per-tap divisions kept col2im instruction-bound at
// 4.5-9.5 us a call (thirty-fifth session's H100 timeline). The rows and columns run downwards, so ky and kx rise.
#pragma once
#include "kernels/launch.h"  // STREHL_HD
#include "nn/im2col.h"

namespace strehl::nn {

// The first and last output row (or column) whose tap reaches padded position p, in [0, out).
template <class Index>
STREHL_HD inline void col2im_reaching(Index p, int kernel, int stride, Index out, Index& first, Index& last) {
  const Index low = p - kernel + 1;  // the smallest stride * y with p - stride * y < kernel
  first = low <= 0 ? 0 : (low + stride - 1) / stride;
  last = p / stride;
  if (last > out - 1) last = out - 1;
}

// Image pixel (n, c, iy, ix) of geometry g (the image side) from the columns (g.rows() x cols, cols = g.columns()),
// with oh x ow = g.out_h() x g.out_w(). entry(offset) is the column entry at that offset (row * cols + column).
template <class Index, class Entry>
STREHL_HD inline float col2im_tap_sum(const ConvGeometry& g, Index oh, Index ow, Index cols, const Entry& entry, Index n,
                                      Index c, Index iy, Index ix) {
  const Index py = iy + g.padding, px = ix + g.padding;
  Index y0, y1, x0, x1;
  col2im_reaching(py, g.kh, g.stride, oh, y0, y1);
  col2im_reaching(px, g.kw, g.stride, ow, x0, x1);
  float sum = 0.f;
  for (Index y = y1; y >= y0; --y) {
    const Index ky = py - y * g.stride;
    const Index row = ((c * g.kh + ky) * g.kw) * cols + (n * oh + y) * ow;
    for (Index x = x1; x >= x0; --x) sum += entry(row + (px - x * g.stride) * cols + x);
  }
  return sum;
}

// The columns as stored.
struct StoredColumns {
  const float* columns;
  template <class Index>
  STREHL_HD float operator()(Index offset) const { return columns[offset]; }
};

}  // namespace strehl::nn
