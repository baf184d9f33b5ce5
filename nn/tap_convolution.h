// A stride-1 convolution to ONE output channel (the SAC heads: 64 -> 1, 3 x 3) as one batched GEMM
// over the input channels and a k x k tap sum, instead of a cuDNN convolution. Such a layer is a
// weight-light pass over a wide input: cuDNN's kernels run it at 1-2 TFLOP/s (0.3-0.6 ms at batch
// 256 on an H100; profiling/results/sac_h100.md), while the GEMMs below stream the input once.
//   forward   T[n, t, p] = sum_c w[c, t] x[n, c, p]            (t: the k*k taps, p: input pixels)
//             y[n, o] = b + sum_t T[n, t, o - pad + tap(t)]   (taps outside the input are zero)
//   backward  S[n, t, p] = dy[n, p + pad - tap(t)]              (zero outside the output)
//             dx[n, c, p] = sum_t w[c, t] S[n, t, p];  dw[c, t] += sum_n sum_p x[n, c, p] S[n, t, p]
// w is PyTorch's 1 x C x k x k weight. Strict fp32 on both backends (cuBLAS / Eigen), or on the GPU
// the channels_last GEMMs on TF32 tensor cores (TapGeometry::tf32).
// channels_last: x and dx stored NHWC; then T and S are (n h w) x taps column-major and each
// product is one GEMM over the whole batch (dw accumulates in it directly, no partials). On the GPU
// with STREHL_TAP_KERNELS=1 (off by default, measured slower: env_switch.h), with channels a multiple of 4 and at
// most 3 x 3 taps, our kernels run the three products instead
// (cuBLAS streamed the 105 MB activation at 1.4 TB/s or less): four channels a thread, 16-byte
// loads, shuffles for T, and for dw fixed blocks of rows summed in order (deterministic).
#pragma once
#include <cstdint>

#include "nn/tensor.h"

namespace strehl::nn {

struct TapGeometry {
  int n, channels, h, w, kernel, padding;
  bool channels_last = false;
  bool tf32 = false;  // GPU, channels_last: the three GEMMs on TF32 tensor cores (gemm_tf32)
  int out_h() const { return h + 2 * padding - kernel + 1; }
  int out_w() const { return w + 2 * padding - kernel + 1; }
  int64_t taps_count() const { return int64_t(n) * kernel * kernel * h * w; }  // floats of T or S
  int64_t partials_count() const { return int64_t(n) * kernel * kernel * channels; }
};

// y: n x 1 x out_h x out_w; bias may be null; taps: taps_count() floats of scratch.
void tap_conv_forward(const Context& ctx, const TapGeometry& g, const float* x, const float* w, const float* bias,
                      float* taps, float* y);
// dw (accumulated) and dx (overwritten) may each be null; shifted: taps_count() floats, partials:
// partials_count() floats of scratch (the per-sample weight gradients, summed in a fixed order;
// unused, may be null, when channels_last).
void tap_conv_backward(const Context& ctx, const TapGeometry& g, const float* x, const float* w, const float* dy,
                       float* shifted, float* partials, float* dw, float* dx);

// out (1 x K x k x k) = the weights w (K x C x k x k) of input channel `channel`, rotated by 180
// degrees: with them tap_conv_forward of dy (K channels, padding k - 1 - pad) gives that channel's
// input gradient of a stride-1 convolution (Conv2d::input_channel_backward).
void flipped_channel_weights(const Context& ctx, int K, int C, int k, int channel, const float* w, float* out);

}  // namespace strehl::nn
