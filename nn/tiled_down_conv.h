// The U-Net's shallow down levels at batch 1 (4x4 convolutions, stride 2, padding 1, strict fp32, NCHW, no bias), their
// input's transform (the eval BatchNorm and LeakyReLU of the level above) applied as the input is staged: one kernel a
// level where the fused forward spends im2col, a cuBLAS SIMT GEMM and its split-K sum (down.0-2: 6.9, 11.1 and 13.3 us
// on an H200 timeline, fifty-first session, for 4.2, 33.6 and 33.6 M multiply-adds).
// On the GPU a block computes a 4 x 4 tile of output pixels for 8 output channels: it stages the tile's input patch of
// every input channel (10 rows of 16 columns from a multiple of 4, by 16-byte asynchronous copies; then transformed in
// place, zero outside the image) and the group's weights, laid out [c][ky][kx][k] beforehand (lay_out_down_weights:
// Conv2d::prepare_inference), by 16-byte copies, and each of its 8 warps sums one eighth of the input channels; a lane
// keeps 4 output channels of one pixel. The warps' partial sums then meet in shared memory:
//   y[k, p] = (s_0 + s_1) + ... + s_7, s_g = group g's sum over its channels c, then ky, then kx, by fmaf from 0 (the
//   padding's taps add 0 x w); group g holds channels [g * ceil(C / 8), (g + 1) * ceil(C / 8)).
// The CPU runs the same sums in the same order from the KCRS weights (the twin, for the parity cases: the same bits);
// Conv2d's CPU forward stays im2col + GEMM. Conv2d::forward_inference uses the kernel on the GPU with
// STREHL_TILED_DOWN_CONV for layers of at most kConv2dMaxChannels inputs (down.0). (Its first form, 4-byte copies of the
// patch and of the KCRS weights into the sums' layout, took down.0 4.2 us against 6.9 for im2col + GEMM, but down.1 and
// down.2 16.5 and 26.6 us against 11.1 and 13.3: its 100-200 copies a thread with their index arithmetic; this form
// 3.3, 12.3 and 19.1 us; fifty-first session, H200.)
#pragma once

#include "nn/channel_transform.h"
#include "nn/tensor.h"

namespace strehl::nn {

struct TiledDownConvGeometry {
  int channels, h, w, out_channels;  // one sample
  static constexpr int kOutputGroup = 8, kChannelGroups = 8, kMaxChannels = 128, kTile = 4;
  // The most input channels Conv2d gives it: on an H200 (fifty-first session) it took down.0 (4 channels) 3.3 us against
  // 6.9 for im2col + GEMM, but down.1 (64) 12.3 against 11.1 and down.2 (128) 19.1 against 13.3 (+ split-K sums): one or
  // two blocks an SM, each transforming its 13-26 K staged values with a division each.
  static constexpr int kConv2dMaxChannels = 16;
  STREHL_TRANSFORM_HD int out_h() const { return h / 2; }
  STREHL_TRANSFORM_HD int out_w() const { return w / 2; }
  // 1 to kMaxChannels inputs, a width a multiple of 4 (rows staged by 16-byte copies), an even height, a multiple of
  // kOutputGroup outputs.
  bool fits() const;
};

// y (out_channels x h / 2 x w / 2) = conv(input(x), w), w: out x in x 4 x 4 (KCRS), laid out by lay_out_down_weights
// on the GPU (`laid`; the CPU twin reads w). x 16-byte aligned on the GPU.
void tiled_down_conv_forward(const Context& ctx, const TiledDownConvGeometry& g, const float* x, const float* w,
                             const float* laid, const ChannelTransform& input, float* y);
// laid[group][c][ky][kx][k] = w[group * 8 + k][c][ky][kx] (out x in x 4 x 4 floats, on ctx's device): the kernel's layout.
void lay_out_down_weights(const Context& ctx, int out_channels, int in_channels, const float* w, float* laid);

}  // namespace strehl::nn
