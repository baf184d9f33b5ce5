// The pix2pix U-Net reconstructor of SPEC section 4 (Isola et al. 2017, UnetGenerator): `levels`
// 4x4 stride-2 convolutions down (widths base, 2 base, 4 base, 8 base, 8 base, ...), transposed
// convolutions back up with the skip concatenated first, BatchNorm except on the outermost layers and
// the innermost down layer, LeakyReLU(0.2) going down, ReLU going up, tanh out; no bias before a
// BatchNorm (as pix2pix). Key names: down.{i}.conv / down.{i}.bn for the level at 64 / 2^(i+1) pixels
// and up.{i}.conv / up.{i}.bn for the transposed convolution back to that level's input size; up.0 is
// the output layer (the only transposed convolution with a bias, then tanh).
#pragma once
#include <functional>
#include <memory>
#include <vector>

#include "nn/batch_norm2d.h"
#include "nn/concat.h"
#include "nn/conv2d.h"
#include "nn/conv_transpose2d.h"
#include "nn/elementwise.h"
#include "nn/implicit_convolution.h"

namespace strehl::nn {

struct UNetConfig {
  int in_channels = 4;
  int out_channels = 1;
  int base_width = 64;  // the paper; tests use 4-8
  int levels = 6;       // 64 x 64 down to 1 x 1
  bool tf32 = false;    // GPU convolutions on TF32 tensor cores (default strict fp32)
  bool measured = false;  // GPU: cuDNN algorithms by timing (Conv2dConfig::measured)
  bool gemm = false;      // GPU convolutions as im2col + cuBLAS GEMMs (Conv2dConfig::gemm): batch-1 inference, unet.conv: gemm
  bool bf16 = false;      // with gemm: bfloat16 weights and GEMM inputs, fp32 sums (Conv2dConfig::bf16)
  bool streamed = false;  // with gemm: <= 16-column products by the weight-streaming kernel (Conv2dConfig::streamed)
  // With gemm, in eval mode: the fused inference forward. Each BatchNorm, bias and activation runs
  // inside the im2col, concat or col2im kernel next to it, and a level's concat is written straight
  // as the transposed convolution's operand. That is 2-3 kernels a level instead of 6-8, with the
  // same bits as the layer-by-layer forward (which backward() needs).
  bool fused = true;
  // With fused, at batch 1: each level (of the implicit kernel's sizes) in one kernel, input
  // transforms, concat and output BatchNorm included, without the dead taps' weights
  // (implicit_convolution.h). Prepared for one input size (prepare_inference); other inputs run the
  // fused forward.
  bool implicit = false;
  int width(int level) const { return base_width << (level < 3 ? level : 3); }
};

class UNet {
 public:
  // Registers every tensor in `slab` (allocate and initialise it afterwards).
  UNet(ParameterSlab& slab, const UNetConfig& config);
  // pix2pix init_weights('normal', 0.02): conv weights N(0, 0.02), BN weights N(1, 0.02), biases 0.
  static Initialiser conv_init() { return Initialiser::normal(0.f, 0.02f); }
  static Initialiser batch_norm_init() { return Initialiser::normal(1.f, 0.02f); }

  void set_training(bool training);
  // bf16 and streamed networks: the layers' weight copies; with implicit also the implicit levels' for
  // a batch-1 input of input_size x input_size (0: none), and with STREHL_LIVE_TAPS on the GPU the innermost level
  // trimmed to its live taps for that size. Call after loading or changing the weights.
  void prepare_inference(const Context& ctx, int input_size = 0);
  // The levels the last forward ran by the implicit kernel ("down.3 down.4 ... up.3"; empty: none).
  std::string implicit_levels() const;
  // x: (n, in_channels, h, w) with h and w multiples of 2^levels. Output (n, out_channels, h, w) in
  // [-1, 1], valid until the next forward.
  // midway (if any) is called once, after the up levels from the innermost to kMidwayLevel have been enqueued: from
  // there on the levels stream little (UNetReconstructor runs the linear reconstruction beside them).
  ConstTensor forward(const Context& ctx, ConstTensor x, const std::function<void()>& midway = {});
  // dy: gradient of the loss with respect to the last forward's output. Accumulates into the slab.
  void backward(const Context& ctx, ConstTensor dy);
  const UNetConfig& config() const { return config_; }
  bool fused_inference() const { return config_.fused && config_.gemm && !training_; }

  static constexpr float kLeakySlope = 0.2f;  // LeakyReLU going down (pix2pix)
  static constexpr int kMidwayLevel = 3;      // forward()'s midway: after up.3 (the paper's: 4.2 M weights; up.2: 1 M)

 private:
  ConstTensor fused_forward(const Context& ctx, ConstTensor x, const std::function<void()>& midway);
  int midway_level() const { return config_.levels > kMidwayLevel ? kMidwayLevel : config_.levels - 1; }
  struct Down {
    std::unique_ptr<ElementwiseActivation> leaky_relu;  // absent on level 0
    std::unique_ptr<Conv2d> conv;
    std::unique_ptr<BatchNorm2d> bn;  // absent on level 0 and the innermost level
    ConstTensor input, conv_out, out;  // of the last forward
    std::unique_ptr<ImplicitConvolution> implicit;  // prepared for this level's batch-1 input size
    TensorStorage implicit_out;
    bool ran_implicit = false;
  };
  struct Up {
    std::unique_ptr<ChannelConcat> concat;  // absent on the innermost level
    std::unique_ptr<ElementwiseActivation> relu;
    std::unique_ptr<ConvTranspose2d> conv;
    std::unique_ptr<BatchNorm2d> bn;              // absent on level 0
    std::unique_ptr<ElementwiseActivation> tanh;  // level 0 only
    ConstTensor input, relu_out, conv_out, out;
    std::unique_ptr<ImplicitConvolution> implicit;
    TensorStorage implicit_out;
    bool ran_implicit = false;
  };
  // The innermost level's two layers trimmed to their live taps (nn/live_taps.h) for one input size, their weights
  // copied from the network's by prepare_inference (GPU, STREHL_LIVE_TAPS); the fused forward runs them there.
  struct LiveInnermost {
    ParameterSlab slab;
    std::unique_ptr<Conv2d> down;
    std::unique_ptr<ConvTranspose2d> up;
    int input_size = 0;
  };
  void prepare_live_innermost(const Context& ctx, int input_size);
  UNetConfig config_;
  std::unique_ptr<LiveInnermost> live_;
  std::vector<Down> down_;
  std::vector<Up> up_;
  ConstTensor input_;
  bool training_ = true;       // as the BatchNorms (their default)
  bool last_was_fused_ = false;  // backward() needs the layer-by-layer forward's tensors
  std::vector<TensorStorage> gradient_sums_;  // per down level: the skip's and the deeper level's gradient
};

}  // namespace strehl::nn
