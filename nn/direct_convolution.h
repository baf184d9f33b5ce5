// A convolution of a small batch computed directly, bias and ReLU included (strict fp32,
// deterministic). The SAC policy acting at batch 1 on the GPU: a 64 -> 64 3x3 layer on 40 x 40 is 59
// MFLOP over 0.4 MB of input and 0.15 MB of weights, where im2col + a cuBLAS GEMM + its split-K
// reduction + the bias pass spend 33 us in four kernels (ncu, H100, critical path). On the GPU a block
// computes an 8 x 8 pixel tile of 8 output channels from shared memory: per chunk of 8 input channels
// it stages the tile's input patch and the chunk's weights, and each thread sums its pixel's 8 outputs
// over c, then ky, then kx; the CPU sums in the same order. Any kernel size, stride and padding whose
// patch fits 48 KB of shared memory; NCHW or NHWC activations, PyTorch's KCRS weights. Conv2d uses it
// on the GPU only, with STREHL_DIRECT_CONV=1 (conv2d.h).
#pragma once
#include <cstdint>

#include "nn/tensor.h"

namespace strehl::nn {

struct DirectConvGeometry {
  int n, channels, h, w, out_channels, kernel, stride, padding;
  bool channels_last = false;
  int out_h() const { return (h + 2 * padding - kernel) / stride + 1; }
  int out_w() const { return (w + 2 * padding - kernel) / stride + 1; }
};

// y = conv(x, w) + bias (bias may be null), then max(., 0) with relu; y: n x out_channels x out_h x
// out_w in the layout of x.
void direct_conv_forward(const Context& ctx, const DirectConvGeometry& g, const float* x, const float* w,
                         const float* bias, bool relu, float* y);

}  // namespace strehl::nn
