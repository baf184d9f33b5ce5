// The U-Net's first down level at batch 1 (a 4x4 convolution, stride 2, padding 1, from a few channels; strict fp32,
// NCHW, no bias), its input's transform (an eval BatchNorm and LeakyReLU, where there is one) applied as the input is
// staged: one kernel where the fused forward spends im2col and a cuBLAS SIMT GEMM (down.0: 2.7 + 4.2 us on an H200
// timeline for 4.2 M multiply-adds; this kernel 4.2 us, fifty-first session). Built for up to 128 channels first, it
// took down.1 (64 -> 128) and down.2 (128 -> 256) 16.5 and 26.6 us against 11.1 and 13.3 for im2col + GEMM + split-K
// sum (its 4-byte copies of 58-117 KB a block and 1 or 2 blocks an SM), so it takes only a few input channels.
// On the GPU a block computes a 4 x 4 tile of output pixels for 8 output channels: it stages the tile's 10 x 10 input
// patch of every input channel (transformed; zero outside the image) and the group's weights ([c][ky][kx][k], by 4-byte
// asynchronous copies) in shared memory, and each of its 8 warps sums one eighth of the input channels; a lane keeps 4
// output channels of one pixel. The warps' partial sums then meet in shared memory:
//   y[k, p] = (s_0 + s_1) + ... + s_7, s_g = group g's sum over its channels c, then ky, then kx, by fmaf from 0 (the
//   padding's taps add 0 x w); group g holds channels [g * ceil(C / 8), (g + 1) * ceil(C / 8)).
// The CPU runs the same sums in the same order (the twin, for the parity cases: the same bits); Conv2d's CPU forward
// stays im2col + GEMM. Conv2d::forward_inference uses the kernel on the GPU with STREHL_TILED_DOWN_CONV.
#pragma once

#include "nn/channel_transform.h"
#include "nn/tensor.h"

namespace strehl::nn {

struct TiledDownConvGeometry {
  int channels, h, w, out_channels;  // one sample
  static constexpr int kOutputGroup = 8, kChannelGroups = 8, kMaxChannels = 16, kTile = 4;
  STREHL_TRANSFORM_HD int out_h() const { return h / 2; }
  STREHL_TRANSFORM_HD int out_w() const { return w / 2; }
  // 1 to kMaxChannels inputs of an even size, a multiple of kOutputGroup outputs.
  bool fits() const;
};

// y (out_channels x h / 2 x w / 2) = conv(input(x), w), w: out x in x 4 x 4 (KCRS).
void tiled_down_conv_forward(const Context& ctx, const TiledDownConvGeometry& g, const float* x, const float* w,
                             const ChannelTransform& input, float* y);

}  // namespace strehl::nn
