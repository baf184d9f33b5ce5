// 2-D convolution (PyTorch nn.Conv2d, NCHW, cross-correlation, square kernel, symmetric padding).
// y[n,o] = sum_c w[o,c] * x[n,c] + b[o].  Gradients: dx = conv^T(dy, w); dw[o,c] += x[n,c] (*) dy[n,o];
// db[o] += sum dy[n,o]. GPU: cuDNN. CPU (and the GPU with `gemm`): im2col of the whole batch, one GEMM, a permute to NCHW.
// GPU layers to one output channel at stride 1 (the SAC heads) run as a batched GEMM and a tap sum
// instead (tap_convolution.h): cuDNN is slow on that shape.
// With `relu`, the layer is y = max(conv + b, 0) with bias and ReLU in one pass (the SAC trunks),
// and backward takes the gradient of that output (the mask comes from the saved output).
#pragma once
#include <memory>
#include <string>

#include "kernels/bfloat16.h"
#include "nn/bf16_activations.h"
#include "nn/channel_transform.h"
#include "nn/cudnn_convolution.h"
#include "nn/direct_convolution.h"
#include "nn/implicit_convolution.h"
#include "nn/layer.h"
#include "nn/parameter_slab.h"
#include "nn/streamed_gemm.h"
#include "nn/tap_convolution.h"
#include "nn/tensor.h"
#include "nn/thin_convolution.h"
#include "nn/tiled_conv3x3.h"

namespace strehl::nn {

struct Conv2dConfig {
  int in_channels = 1, out_channels = 1, kernel = 3, stride = 1, padding = 0;
  bool bias = true;
  Initialiser weight_init = Initialiser::xavier_uniform();
  Initialiser bias_init = Initialiser::zeros();
  bool tf32 = false;  // GPU only: TF32 tensor cores (the CPU path is always fp32)
  bool relu = false;  // fused ReLU epilogue
  bool measured = false;  // GPU only: cuDNN algorithms chosen by timing them (cudnnFind), not heuristics
  // Input, output and their gradients stored NHWC (channels_last.h); the weights stay KCRS. On the
  // GPU cuDNN's NHWC kernels (TF32 tensor cores' layout) run on a KRSC copy of the weights; the CPU
  // computes in NCHW between layout copies.
  bool channels_last = false;
  // GPU, NCHW: forward and backward as im2col + cuBLAS GEMMs (the CPU's formulation; with tf32 on TF32
  // tensor cores) instead of cuDNN. At batch 1 a layer is then a weight-streaming matrix product (the U-Net
  // in the loop); at a training batch the U-Net's wide GEMMs (unet.conv: gemm).
  bool gemm = false;
  // With gemm (and on the CPU): forward on bfloat16 weights and inputs, fp32 accumulation and output
  // (the reduced-precision U-Net in the loop, control.unet_math: bf16). Needs prepare_inference().
  bool bf16 = false;
  // With gemm on the GPU: products of at most 16 columns (deep layers at batch 1) by the weight-
  // streaming kernel (streamed_gemm.h) instead of cuBLAS. Transposed convolutions need prepare_inference().
  bool streamed = false;
  // GPU: the forward of a batch of at most kSmallBatch as im2col + GEMM (33 us in four kernels per
  // 64 -> 64 layer at batch 1) instead of cuDNN, whose kernels run such a layer at 3 TFLOP/s (the SAC
  // policy acting: 41 us a layer on an H100, ncu); with STREHL_DIRECT_CONV=1 by the direct kernel
  // (direct_convolution.h; strict fp32, bias and ReLU included); with STREHL_IMPLICIT_CONV=1 a batch of
  // one 3x3 layer by the implicit kernel (implicit_convolution.h; the same); unless STREHL_TILED_CONV3X3=0 a
  // strict-fp32 NCHW 3x3 'same' layer (to a multiple of 8 channels or to one: the heads) by the tiled kernel
  // (tiled_conv3x3.h; the same). One-channel layers (the heads) take the tap convolution otherwise. Training
  // batches stay cuDNN's.
  bool small_batch_gemm = false;
  static constexpr int kSmallBatch = 4;
  // GPU, channels_last layers to one channel (the SAC heads' tap convolutions): their GEMMs on TF32
  // tensor cores (TapGeometry::tf32). The CPU is unchanged.
  bool tf32_taps = false;
};

class Conv2d {
 public:
  // Registers "<name>.weight" (out x in x k x k) and, with bias, "<name>.bias" (out).
  Conv2d(ParameterSlab& slab, const std::string& name, const Conv2dConfig& config);

  Dims output_dims(Dims input) const;
  // The output lives in this layer until the next forward.
  ConstTensor forward(const Context& ctx, ConstTensor x);
  // x: the input of the last forward. Accumulates dw (and db) unless skipped; returns dx unless skipped.
  ConstTensor backward(const Context& ctx, ConstTensor x, ConstTensor dy, InputGrad input_grad = InputGrad::compute,
                       ParamGrad param_grad = ParamGrad::accumulate);
  // backward() that returns the gradient of ONE input channel only (n x 1 x h x w; the SAC critics'
  // d/d action): a tap convolution of dy with that channel's flipped weights instead of the whole
  // input gradient (a 64 -> 1 pass where cuDNN's would be 64 -> 11). Stride 1, 'same' padding.
  ConstTensor input_channel_backward(const Context& ctx, ConstTensor x, ConstTensor dy, int channel,
                                     ParamGrad param_grad = ParamGrad::accumulate);
  const Conv2dConfig& config() const { return config_; }
  // "<name>: <the cuDNN algorithms of the shape used last>", for benchmarks.
  std::string describe_plan() const;
  // forward() of input(x) (channel_transform.h), with the transform applied inside im2col: the U-Net's
  // fused inference forward. GEMM layers only (gemm, NCHW, no bias or ReLU).
  ConstTensor forward_inference(const Context& ctx, ConstTensor x, const ChannelTransform& input);
  // y = tanh(forward(x)) * scale[pixel] (scale: one h x w plane) in one kernel where the GPU runs this layer by the tiled
  // kernel (the acting policy's mean head to its masked action); false, nothing done, elsewhere.
  bool forward_masked_tanh(const Context& ctx, ConstTensor x, const float* scale, Tensor y);
  // Whether forward() of x runs im2col + GEMM then the bias (+ ReLU) pass, so that forward_transformed() may stand in.
  bool forward_is_im2col_gemm(const Context& ctx, Dims x) const;
  // That forward of input(x) (the transform inside im2col), with this layer's bias and ReLU applied (`own_output`)
  // or left for the next layer (then output_transform() is what the next layer's input needs): the acting policy's
  // trunk (ConvReluStack::forward_inference). Only where forward_is_im2col_gemm().
  ConstTensor forward_transformed(const Context& ctx, ConstTensor x, const ChannelTransform& input, bool own_output);
  ChannelTransform output_transform() const;  // + bias, then ReLU where the layer has them
  // bf16 layers: copies the weights to bfloat16 for the forwards; layers the tiled down kernel takes: lays them out for
  // it (STREHL_TILED_DOWN_CONV). Again after every change to them.
  void prepare_inference(const Context& ctx);
  const float* weight_values() const { return slab_.value(weight_); }  // out x in x k x k, in the slab

  // Mixed precision (the SAC trunks with sac.math: bf16; channels_last layers with bias and fused
  // ReLU, conv2d_bf16.cpp): the forward on bfloat16 NHWC activations and a bfloat16 copy of the
  // weights with fp32 sums, rounded to bf16, then bias and ReLU, rounded again. GPU: cuDNN's bf16
  // tensor-core kernels; CPU: the fp32 GEMM formulation on the same rounded inputs and weights,
  // rounded where the GPU rounds. The output lives in this layer until the next forward.
  // x holds in_channels channels a pixel, or bf16_input_channels(): in_channels rounded up to
  // kBf16ChannelMultiple, the extra ones zero (the layout cuDNN's bf16 tensor-core kernels need; a bf16
  // trunk stores its input so, and an unpadded input is padded in a copy on the GPU). dx has x's layout.
  int bf16_input_channels() const;
  ConstBf16Tensor forward_bf16(const Context& ctx, ConstBf16Tensor x);
  // The same output written in fp32 into y (the same values, widened, in the epilogue's one pass): the
  // last stage of a bf16 trunk, whose readers are fp32 layers. Its backwards take y and dy in fp32.
  void forward_bf16(const Context& ctx, ConstBf16Tensor x, Tensor y);
  // Its backward (dy: the gradient of that output, bf16): the ReLU's mask and the bias gradient in one
  // pass, the weight gradient in bf16 added into the slab's fp32 one, and dx in bf16 unless skipped.
  ConstBf16Tensor backward_bf16(const Context& ctx, ConstBf16Tensor x, ConstBf16Tensor dy,
                                InputGrad input_grad = InputGrad::compute, ParamGrad param_grad = ParamGrad::accumulate);
  ConstBf16Tensor backward_bf16(const Context& ctx, ConstBf16Tensor x, ConstTensor y, ConstTensor dy,
                                InputGrad input_grad = InputGrad::compute, ParamGrad param_grad = ParamGrad::accumulate);
  // input_channel_backward() of forward_bf16: the one channel's gradient, fp32 (n x 1 x h x w).
  ConstTensor input_channel_backward_bf16(const Context& ctx, ConstBf16Tensor x, ConstBf16Tensor dy, int channel,
                                          ParamGrad param_grad = ParamGrad::accumulate);
  ConstTensor input_channel_backward_bf16(const Context& ctx, ConstBf16Tensor x, ConstTensor y, ConstTensor dy,
                                          int channel, ParamGrad param_grad = ParamGrad::accumulate);

 private:
  void check_input(Dims x) const;
  ConvolutionShape shape(Dims x) const;
  // forward()'s bias (+ ReLU) pass over its GEMM's output y (none without bias or ReLU)
  void add_own_output(const Context& ctx, Tensor y, const float* bias, bool channels_last) const;
  // NCHW, im2col (of input(x)) + GEMM, CPU or GPU; fp32 weights other than the slab's may be given
  void gemm_forward(const Context& ctx, ConstTensor x, float* y, const ChannelTransform& input = {},
                    const float* weight = nullptr);
  // NCHW, im2col + GEMM, CPU or GPU; dw, dx nullable; weight as gemm_forward's
  void gemm_backward(const Context& ctx, ConstTensor x, ConstTensor dy, float* dw, float* dx,
                    const float* weight = nullptr);
  // The GEMMs above on TF32 tensor cores: tf32 layers of the GEMM formulation (gemm). A small batch's
  // forward (small_batch_gemm, the SAC policy acting) stays strict fp32, as it was timed.
  bool gemm_on_tf32() const { return config_.tf32 && config_.gemm; }
  // Whether the GPU runs this layer's forward and gradients as GEMMs, not cuDNN (`gemm` is NCHW only).
  bool gemm_formulation() const { return config_.gemm && !config_.channels_last; }
  StreamedGemmCounts* streamed_counts() { return config_.streamed ? &streamed_counts_ : nullptr; }  // weight_product's
  // backward()'s checks, then dy through the fused ReLU (when there is one); with `params` also
  // accumulates the bias gradient (on the GPU in the ReLU's pass).
  ConstTensor output_gradient(const Context& ctx, ConstTensor x, ConstTensor dy, bool params);
  // The weight gradient (accumulated, when `params`) and dx (when given) of the gradient dz behind the ReLU.
  void gradients(const Context& ctx, ConstTensor x, ConstTensor dz, bool params, Tensor dx);
  // input_channel_backward's checks of `channel` and the layer's shape
  void check_channel_gradient(int channel) const;
  // The gradient of input `channel` from dz behind the ReLU (fp32, as stored): a tap convolution.
  ConstTensor channel_input_gradient(const Context& ctx, Dims x, ConstTensor dz, int channel);
  // bf16 (conv2d_bf16.cpp): the checks; the KRSC bfloat16 weights (GPU); the CPU's rounded fp32 KCRS
  // weights; backward_bf16's products behind the ReLU.
  void check_bf16(Dims x) const;
  Dims logical_input(Dims x) const;  // x with in_channels (a stored input may carry padding channels)
  ConstBf16Tensor cudnn_input_bf16(const Context& ctx, ConstBf16Tensor x);  // x padded to bf16_input_channels()
  const bfloat16_bits* bf16_weight(const Context& ctx);
  const float* rounded_weight(const Context& ctx);
  void bf16_gradients(const Context& ctx, ConstBf16Tensor x, ConstBf16Tensor dz, bool params, Bf16Tensor dx);
  Bf16Tensor convolve_bf16(const Context& ctx, ConstBf16Tensor x);  // into output_bf16_, before bias and ReLU
  // dz behind the ReLU, with the bias gradient when `params`: of a bf16 output, or of an fp32 one (y)
  Bf16Tensor bf16_output_gradient(const Context& ctx, ConstBf16Tensor x, ConstBf16Tensor dy, bool params);
  Bf16Tensor bf16_output_gradient(const Context& ctx, ConstBf16Tensor x, ConstTensor y, ConstTensor dy, bool params);
  ConstBf16Tensor bf16_backward_from(const Context& ctx, ConstBf16Tensor x, ConstBf16Tensor dz, InputGrad input_grad,
                                     bool params);
  ConstTensor bf16_channel_gradient_from(const Context& ctx, ConstBf16Tensor x, ConstBf16Tensor dz, int channel,
                                         bool params);
  const float* cudnn_weight(const Context& ctx);  // the slab's KCRS weight, or its KRSC copy when channels_last
  // A batch-1 3x3 'same' layer by the implicit kernel, bias and ReLU included; false (nothing done)
  // for another shape.
  bool implicit_forward(const Context& ctx, ConstTensor x, const float* bias, Tensor y);
  bool tap_shaped() const { return config_.out_channels == 1 && config_.stride == 1; }  // tap_convolution.h's shape
  bool uses_taps(const Context& ctx) const { return ctx.on_gpu() && tap_shaped(); }
  // The GPU's strict-fp32 NCHW 3x3 'same' layers from a few channels at a training batch (the SAC first
  // stages): forward and weight gradient by thin_convolution.h instead of cuDNN (STREHL_THIN_CONV=0: cuDNN).
  bool uses_thin(const Context& ctx, Dims x) const;
  ThinConvGeometry thin_geometry(Dims x) const { return {x.n, x.c, x.h, x.w, config_.out_channels}; }
  // The GPU's strict-fp32 NCHW 3x3 'same' layers at a small batch (the policy acting) by tiled_conv3x3.h, bias
  // and ReLU included, unless STREHL_TILED_CONV3X3=0.
  bool uses_tiled(const Context& ctx, Dims x) const;
  // forward_inference() of a batch-1 4x4 stride-2 fp32 layer by the tiled down kernel (tiled_down_conv.h), on the GPU
  // with STREHL_TILED_DOWN_CONV, where prepare_inference() laid out its weights and the streamed product does not take it
  bool uses_tiled_down(const Context& ctx, ConstTensor x) const;
  TiledConv3x3Geometry tiled_geometry(Dims x) const { return {x.n, x.c, x.h, x.w, config_.out_channels}; }
  TapGeometry tap_geometry(Dims x) const {
    return {x.n, x.c, x.h, x.w, config_.kernel, config_.padding, config_.channels_last, config_.tf32_taps};
  }
  ParameterSlab& slab_;
  Conv2dConfig config_;
  int weight_ = -1, bias_ = -1;
  TensorStorage output_, input_grad_, relu_grad_, taps_, tap_partials_;
  TensorStorage channel_weight_, channel_grad_;                 // input_channel_backward
  TensorStorage thin_partials_;                                  // the thin weight gradient's per-block sums
  bool thin_forward_ = false;                                    // the last forward ran the thin kernel
  TensorStorage weight_krsc_, weight_grad_krsc_, ones_;         // channels_last (GPU)
  TensorStorage cpu_input_, cpu_output_, cpu_input_grad_;       // channels_last on the CPU: NCHW copies
  Buffer<float> weight_tiled_down_;  // the tiled down kernel's layout of the weights (prepare_inference)
  Buffer<bfloat16_bits> weight_bf16_;                            // bf16; on the CPU also forward_bf16's
  Bf16TensorStorage output_bf16_, relu_grad_bf16_, input_grad_bf16_;  // forward_bf16 and its backward
  Bf16TensorStorage input_padded_bf16_, input_grad_padded_bf16_;      // (GPU: an input not stored padded)
  bool bf16_output_ = false;  // output_bf16_ holds the last bf16 forward's output (not an fp32 one's convolution)
  Buffer<bfloat16_bits> weight_krsc_bf16_, weight_grad_krsc_bf16_;     // (GPU: cuDNN's bf16 operands)
  TensorStorage weight_rounded_, weight_grad_staging_, bf16_staging_;  // (CPU: the fp32 twin; dz in fp32)
  bool prepared_ = false;                                        // prepare_inference() has run
  StreamedGemmCounts streamed_counts_;                           // streamed: the split product's arrivals
  const float* fused_output_ = nullptr;  // the output buffer cuDNN's fused bias + ReLU last wrote (zeroed once)
  CudnnConvolution cudnn_;
  std::unique_ptr<ImplicitConvolution> implicit_;  // implicit_forward's, for the last input size
};

}  // namespace strehl::nn
