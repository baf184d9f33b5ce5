// 3x3 'same' convolutions (stride 1, padding 1) at a training batch, strict fp32, NCHW, by our kernels:
// - the forward and weight gradient of layers from a few input channels: the SAC networks' first stages
//   (10 or 11 -> 64 on 40 x 40 at batch 256). cuDNN runs their forward at about 21 TFLOP/s and their weight
//   gradient at 16-19 (H100, profiling/results/bench_conv_h100.csv: 0.22-0.24 ms and 0.30-0.37 ms), a third
//   of the FMA peak: a reduction over 90-99 values gives its GEMM tiles little to do;
// - the weight gradient of wider layers, in chunks of 16 input channels. Conv2d does not use it there: for
//   the SAC trunks' 64 -> 64 layers it made the strict-fp32 update 0.16 ms slower than cuDNN's Winograd
//   (19.86 against 19.70 ms, H100, profiling/results/sac_speed.md section 18).
// A thread keeps a 4-pixel x 8-channel (forward) or an 8-channel x 3-tap (weight gradient) block of sums
// in registers over inputs staged in shared memory.
//   forward: y = max(conv(x, w) + bias, 0) (bias nullable, ReLU optional); each output's sum runs over
//            c, then ky, then kx, with fmaf, from 0, then + bias.
//   weight gradient: dw[k, c, ky, kx] += sum over samples and pixels of dz[n, k, p] x[n, c, p + tap]:
//            per block of samples and rows a partial sum over its samples, then its pixels in row-major
//            order (fmaf, from 0), written to `partials`, then added to dw in block order: a fixed
//            order, so runs and graph replays give the same bits.
// The CPU runs the same sums in the same order (the GPU's twin, for the parity cases: the same bits on an
// H100); Conv2d uses the GPU kernels for the first stages unless STREHL_THIN_CONV=0 (conv2d.h).
#pragma once
#include <cstdint>

#include "nn/tensor.h"

namespace strehl::nn {

struct ThinConvGeometry {
  int n, channels, h, w, out_channels;
  static constexpr int kMaxChannels = 16;  // input channels of the forward; of a weight-gradient block
  static constexpr int kOutputGroup = 8;   // output channels a thread sums
  // Whether the forward and weight gradient take this shape: at most kMaxChannels inputs, outputs a
  // multiple of kOutputGroup (at most 128), a width that is a multiple of 4 (a thread's pixels) and at most 64.
  bool fits() const;
  bool weight_gradient_fits() const;  // the same without the limit on input channels
  int64_t partials_count() const;  // the weight gradient's scratch, in floats
};

// y: n x out_channels x h x w.
void thin_conv_forward(const Context& ctx, const ThinConvGeometry& g, const float* x, const float* w,
                       const float* bias, bool relu, float* y);
// dw (out x in x 3 x 3) += the weight gradient of dz (n x out x h x w, the gradient behind the ReLU);
// partials: partials_count() floats of scratch. Needs weight_gradient_fits().
void thin_conv_weight_gradient(const Context& ctx, const ThinConvGeometry& g, const float* x, const float* dz,
                               float* partials, float* dw);

}  // namespace strehl::nn
