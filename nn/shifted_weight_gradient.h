// The weight gradient of a stride-1 'same' convolution (the SAC trunks' 3x3 layers, strict fp32, NCHW)
// as one GEMM per tap over shifted views of a zero-padded, channel-major copy of the input, split
// over chunks of the summed (n, y, x) axis and then summed in a fixed order. cuDNN's best
// deterministic backward-filter takes 1.22 ms for the 64 -> 64 layer at batch 256 on an H100
// (25 TFLOP/s, where its forward runs at 50: profiling/results/bench_conv_h100.csv), four times per
// SAC update; im2col + GEMM would copy the input nine times. Here:
//   xp[c][g + n P + (i + p) Wp + (j + p)] = x[n, c, i, j] (zeros around each plane; g zeros either
//   side of a row so that every shift stays inside it), dyp[k][n P + (i + p) Wp + (j + p)] = dy[n, k, i, j],
//   dw[k, c, ky, kx] += sum_q dyp[k][q] xp[c][g + q + (ky - p) Wp + (kx - p)]
// with P = Hp Wp the padded plane: dyp is zero off the interior, so the shifted reads that cross a
// plane's edge meet zeros. Off unless STREHL_SHIFTED_WGRAD=1 (not yet timed on a GPU).
#pragma once
#include <cstdint>

#include "engine/core/context.h"

namespace strehl::nn {

struct ShiftedWgradGeometry {
  int n, c, k, h, w, kernel, padding;  // input n x c x h x w, output k channels, stride 1, 2 padding = kernel - 1
  int hp() const { return h + 2 * padding; }
  int wp() const { return w + 2 * padding; }
  int64_t summed() const { return int64_t(n) * hp() * wp(); }  // the GEMMs' inner length before the split
};

// dw (k x c x kernel x kernel, KCRS) += the weight gradient of x (n x c x h x w) and dy (n x k x h x w).
// splits: chunks of the inner axis (0: twice the SMs on the GPU, one on the CPU). Deterministic.
void shifted_weight_gradient(const Context& ctx, const ShiftedWgradGeometry& g, const float* x, const float* dy,
                             float* dw, int splits = 0);

// The padded, channel-major copy: dst[c][guard + n P + (i + p) Wp + (j + p)] = src[n, c, i, j], every
// other float of the c rows (each `row` long) zero. Public for the CUDA lambda.
void pad_channel_major(const Context& ctx, const float* src, int n, int c, int h, int w, int padding, int64_t guard,
                       int64_t row, float* dst);

}  // namespace strehl::nn
