// A U-Net level at batch 1 in one kernel: the 4x4 stride-2 convolution (padding 1) or transposed
// convolution, its input's BatchNorm and activation applied as the input is read (the skip and the
// deeper level's output read in place of their concat), and its own BatchNorm (or bias and tanh)
// applied as it is written. The fused forward (unet.h) spends two to four kernels on a level (im2col
// or the concat, the GEMM, the split-K sum, col2im), and its GEMMs read the weights of taps that only
// ever meet the zero padding (three quarters of them on the 2 x 2 and 1 x 1 levels: 25 MB of the
// paper U-Net's 117 MB in fp32).
//
// How it runs on the GPU. A block computes 8 R output channels (R a warp: 8, 4 or 1 as a band has
// <= 4, 16 or more output pixels) for one band of at most 64 output pixels (128 for the 64-wide
// output; the whole image on the deep levels) against one chunk of 32 L input channels, one channel a
// lane. It stages the chunk's transformed input rows that the band reads in shared memory; each lane
// reads its channel's 16 weights of each row (laid out so that a warp's loads are 512 contiguous
// bytes: ImplicitConvolution::prepare) and adds every product into the row's output pixels, all
// indices known at compile time; the warp then sums over its lanes. The chunks' partial sums go to a
// workspace, and the last block of a row group and band to arrive adds them in chunk order and writes
// the output: one kernel, deterministic.
// On the CPU the same per-channel sums run serially: the reference of the kernel's arithmetic and
// layout (slow; the CPU U-Net uses the GEMM formulation unless asked).
//
// On the GPU a layer of at least 16 output channels can run its products on tensor cores instead
// (STREHL_IMPLICIT_MMA, or prepare's tensor_cores): the same staging, transforms, chunks and last-block
// sum, but each warp computes a 16-row tile of output channels for the band's pixels by mma.sync, its
// B operand gathered from the staged input in registers (no im2col).
// - 4x4 layers in bf16 (m16n8k16, fp32 sums): one input channel's 16 taps (four channels' four centre
//   taps on the centre-only levels) a step; the weights packed so that a lane reads its A fragment as
//   one 16-byte load and a warp a step's 512 contiguous bytes, requested a group of steps ahead.
// - 3x3 layers in fp32 (m16n8k8 TF32, three products a step: 3xTF32, about fp32's accuracy): the
//   layer's KCRS weights read in place, 8 of a row's 9 x channels a step; the staged window has a zero
//   border, so no tap needs a bounds test.
// Their sums' order differs from the lanes', so they follow the CPU within a tolerance; each has a
// CPU twin with its own fragments and order (the tests' reference).
#pragma once
#include <cstdint>
#include <optional>
#include <string>

#include "engine/core/buffer.h"
#include "engine/core/context.h"
#include "kernels/arrival_counts.h"
#include "kernels/bfloat16.h"
#include "nn/channel_transform.h"
#include "nn/tensor.h"

namespace strehl::nn {

// down: a 4x4 stride-2 convolution (padding 1, Conv2d's out x in x 4 x 4 weights); up: its transposed
// convolution (ConvTranspose2d's in x out x 4 x 4); same: a 3x3 stride-1 convolution with padding 1
// (the SAC policy's layers, KCRS weights read in place, fp32).
enum class ImplicitKind { down, up, same };

struct ImplicitLayer {
  ImplicitKind kind = ImplicitKind::down;
  int in_channels = 0, out_channels = 0;
  int size = 0;                // input size x size
  bool channels_last = false;  // NHWC input and output (else NCHW)
  int out_size() const;
  // The sizes a kernel is built for: 4x4 convolutions from 2 to 64 pixels, transposed ones from 1 to
  // 32 (powers of 2: every level of a 6-level U-Net on 64 x 64); 3x3 ones on 8, 16, 32, 40 or 64.
  bool size_supported() const;
  std::string describe() const;  // "3x3 convolution from 40 x 40, 64 -> 64 channels"
};

// The input: channels [0, a_channels) from a through ta, the rest from b through tb (b may be null
// when a has them all), each size x size, at batch 1.
struct ImplicitInput {
  const float* a = nullptr;
  int a_channels = 0;
  ChannelTransform ta;
  const float* b = nullptr;
  ChannelTransform tb;
};

// How the kernel splits a layer (a function of the layer and the card's SM count only).
struct ImplicitPlan {
  int rows_per_warp = 1, rows_per_block = 8, row_groups = 1;
  int band_rows = 1, bands = 1;  // output rows a block computes (all of them up to 64 pixels)
  int padded_in = 32;        // in_channels rounded up to 32; on tensor cores to 16, or 32 for centre taps (zero weights beyond)
  int chunk_channels = 32;   // input channels a block sums over (a multiple of 32; of 8 on tensor cores)
  int chunks = 1;
  bool tensor_cores = false;  // mma tiles: rows_per_warp 16, and warp_splits warps share a tile's channels
  int warp_splits = 1;
  static ImplicitPlan of(const ImplicitLayer& layer, int sm_count, bool tensor_cores = false);
  // Whether the tensor-core kernels take the layer: a built size, at least 16 output channels.
  static bool tensor_cores_take(const ImplicitLayer& layer);
  // The blocks an SM the tensor-core plans aim at: 1, or 2 with STREHL_MMA_ONE_BLOCK=0 (read once a process).
  static int tensor_blocks_per_sm();
};

class ImplicitConvolution {
 public:
  explicit ImplicitConvolution(const ImplicitLayer& layer);
  // Whether forward() takes this input: batch 1, a supported square size, the layer's channels.
  bool takes(Dims input) const;
  // Packs `weight` (PyTorch's layout, on ctx's side) as the kernel reads it, in bfloat16 with bf16
  // (then the staged input is rounded to bfloat16 too, as the bf16 GEMM's operand); allocates the
  // workspace. Again after every change to the weights, except for `same` layers, which read `weight`
  // in place (it must outlive this object). sm_count 0: the card's (132 on the CPU); tests pass one
  // SM to put the channels into fewer chunks. tensor_cores (a layer they take; 4x4 in bf16, 3x3 in
  // fp32): the mma kernels; unset, STREHL_IMPLICIT_MMA says on the GPU, and the CPU runs the lanes' sums.
  // Asked for on the CPU, it runs the mma kernels' twins (the same fragments and order of sums).
  void prepare(const Context& ctx, const float* weight, bool bf16, int sm_count = 0,
               std::optional<bool> tensor_cores = std::nullopt);
  // y (out_channels x out_size x out_size) = out(conv(input)). On ctx's stream; graph-capturable.
  void forward(const Context& ctx, const ImplicitInput& input, const ChannelTransform& out, float* y);
  const ImplicitLayer& layer() const { return layer_; }
  const ImplicitPlan& plan() const { return plan_; }

 private:
  ImplicitLayer layer_;
  ImplicitPlan plan_;
  bool bf16_ = false, prepared_ = false;
  const float* weight_in_place_ = nullptr;  // same: the caller's KCRS weights
  Buffer<float> weight_;                // packed fp32
  Buffer<bfloat16_bits> weight_bf16_;   // packed bf16 (for the lanes or, with tensor cores, as mma fragments)
  Buffer<float> partials_;              // chunks x out_channels x out pixels (chunks > 1)
  ArrivalCounts arrivals_;              // per row group and band: blocks done (reset by the last one)
};

}  // namespace strehl::nn
