// 3x3 'same' convolutions (stride 1, padding 1) at a small batch, strict fp32, NCHW, bias and ReLU
// included: the SAC policy acting in the critical path (trunk 10 -> 64 and 64 -> 64, mean head 64 -> 1, on
// 40 x 40 at batch 1). There im2col + a cuBLAS SIMT GEMM (26-50 blocks) + its split-K reduce + a bias pass
// take 22-25 us a 64 -> 64 layer under ncu (H200, forty-fifth session) for 59 M FMAs, about 2 us of the
// card's FMA rate; the head's tap convolution takes three kernels.
// On the GPU a block computes an 8 x 8 pixel tile of 8 output channels (or the one) of one sample (200
// blocks on the policy's trunk layers): it stages the tile's input patch and the group's weights of every
// input channel in shared memory by asynchronous copies (16-byte ones where the rows allow:
// STREHL_TILED_WIDE_COPIES), and each of its 8 warps sums one eighth of the input channels. A lane keeps 4 output channels x 4 pixels of a row in registers (1 x 2 for one output
// channel): per input channel and kernel row it reads 6 input values and 3 x 4 weights and adds 48
// products. The warps' partial sums then meet in shared memory.
//   y[n, k, p] = finish(((s_0 + s_1) + ... + s_7) + bias[k]), finish = ReLU, nothing or tanh(.) * scale[p], where s_g is
//   group g's sum over its input channels c, then ky, then kx, by fmaf from 0 (the padding's taps add
//   0 x w); group g holds channels [g * ceil(C / 8), (g + 1) * ceil(C / 8)).
// The CPU runs the same sums in the same order (the GPU's twin, for the parity cases: the same bits).
// Conv2d uses the GPU kernel for a small batch unless STREHL_TILED_CONV3X3=0 (conv2d.h). Under ncu on an H200 a
// 64 -> 64 layer takes 12.3-12.6 us and the head 7.5 us, caches flushed (forty-sixth session): still 4-6x the FMA
// time. Having each warp stage its own channels in two halves and sum the first while the second arrived (the same
// sums) made the path 3.4 us slower on an H100 (forty-seventh session), so the block stages them all at once.
// The 16-byte copies took the path 4-6 us faster on an H200 (forty-ninth session); a 64 -> 64 layer still took about
// 10 us in the timeline, so its copies were not most of its time. Since the fifty-second session each layer is a
// dependent launch that asks L2 for its weights before it waits for the layer ahead, at the largest shared-memory
// carveout, with the patch's rows 24 floats apart (fewer bank conflicts): 5 us off the fp32 path on an H200.
#pragma once
#include <cstdint>

#include "nn/tensor.h"

namespace strehl::nn {

struct TiledConv3x3Geometry {
  int n, channels, h, w, out_channels;
  static constexpr int kOutputGroup = 8;   // output channels a block computes (of a layer with more than one)
  static constexpr int kChannelGroups = 8; // the block's warps, each over its share of the input channels
  static constexpr int kMaxChannels = 64;  // input channels whose patch and weights fit in shared memory (96 KB at 8 outputs)
  // Whether the kernel takes this shape: 1 to kMaxChannels inputs, 1 output or a multiple of kOutputGroup.
  bool fits() const;
};

// What the epilogue does with a sum: + bias (null: none), then ReLU, or with tanh_scale tanh(...) * tanh_scale[pixel]
// (a plane of h x w: the acting policy's mean head to its masked action, without a kernel of its own).
struct TiledEpilogue {
  const float* bias = nullptr;
  bool relu = false;
  const float* tanh_scale = nullptr;
};

// y (n x out_channels x h x w) = finish(conv(x, w)), finish by the epilogue.
void tiled_conv3x3_forward(const Context& ctx, const TiledConv3x3Geometry& g, const float* x, const float* w,
                           const TiledEpilogue& epilogue, float* y);

}  // namespace strehl::nn
