// 2-D transposed convolution (PyTorch nn.ConvTranspose2d): the adjoint of a Conv2d from the output
// back to the input. Weight (in x out x k x k); output size (in - 1) * stride - 2 * padding + k.
// y = conv^T(x, w) + b.  Gradients: dx = conv(dy, w); dw[c,o] += x[n,c] (*) dy[n,o]; db[o] += sum dy.
// GPU: cuDNN's backward-data as the forward. CPU (and the GPU with `gemm`): one GEMM into columns, then col2im;
// backward as im2col of dy and two GEMMs.
#pragma once
#include <string>

#include "nn/concat.h"
#include "nn/conv2d.h"
#include "nn/im2col.h"

namespace strehl::nn {

class ConvTranspose2d {
 public:
  // Registers "<name>.weight" (in x out x k x k) and, with bias, "<name>.bias" (out).
  ConvTranspose2d(ParameterSlab& slab, const std::string& name, const Conv2dConfig& config);

  Dims output_dims(Dims input) const;
  ConstTensor forward(const Context& ctx, ConstTensor x);
  ConstTensor backward(const Context& ctx, ConstTensor x, ConstTensor dy, InputGrad input_grad = InputGrad::compute);
  const Conv2dConfig& config() const { return config_; }
  // forward() as output(conv^T(x) + b) (channel_transform.h) with the transform inside col2im, on an
  // input of dims x given as the U-Net's transformed concat (gathered_operand.h): the streamed kernel gathers
  // it as it reads it, other products read it written CNHW (NCHW at batch 1), as floats or, for bf16 layers,
  // bfloat16. The U-Net's fused inference forward; GEMM layers only.
  ConstTensor forward_inference(const Context& ctx, Dims x, const ConcatOperand& operand, ChannelTransform output);
  // The same without its col2im: the product's columns (held by the layer until its next call; a split streamed
  // product's chunk sums, unsummed) and the image they make, read value by value by the next level's concat
  // (ConcatOperand's b_image), so that no kernel writes it nor adds the chunks.
  Col2imImage forward_inference_columns(const Context& ctx, Dims x, const ConcatOperand& operand, ChannelTransform output);
  // bf16 and streamed layers (Conv2dConfig): the weights as those forwards read them (bfloat16; laid out
  // as (out k k) x in); again after every change to the weights.
  void prepare_inference(const Context& ctx);
  const float* weight_values() const { return slab_.value(weight_); }  // in x out x k x k, in the slab
  const float* bias_values() const { return bias_ >= 0 ? slab_.value(bias_) : nullptr; }  // null without a bias

 private:
  void check_input(Dims x) const;
  // The convolution this layer is the adjoint of: from our output (big) to our input (small).
  ConvolutionShape adjoint_shape(Dims x) const;
  ConvGeometry adjoint_geometry(Dims x) const;
  // unsummed (forward_inference_columns): a split streamed product's chunk sums are left in `work`, *unsummed says where
  void gemm_columns(const Context& ctx, Dims x, const float* x_cnhw, const bfloat16_bits* x_bf16, float* columns,
                    void* work, SplitSums* unsummed = nullptr);
  size_t gemm_work_bytes(const Context& ctx, Dims x) const;  // the streamed product's workspace
  void check_inference(Dims x, const ConcatOperand& operand, const ChannelTransform& output) const;
  Col2imImage product_inference(const Context& ctx, Dims x, const ConcatOperand& operand, ChannelTransform output,
                                float* columns, void* partials, SplitSums* unsummed = nullptr);
  ParameterSlab& slab_;
  Conv2dConfig config_;
  int weight_ = -1, bias_ = -1;
  TensorStorage output_, input_grad_;
  Buffer<bfloat16_bits> weight_bf16_;  // bf16 (laid out as weight_rows_ when streamed)
  Buffer<float> weight_rows_;          // streamed: (out k k) x in
  StreamedGemmCounts streamed_counts_; // streamed: the split product's arrivals
  TensorStorage operand_;              // forward_inference: the operand, written where it is not gathered
  Buffer<bfloat16_bits> operand_bf16_; // the same for bf16 layers
  Buffer<float> columns_;              // forward_inference_columns: the product's columns
  Buffer<float> columns_work_;         // and its split product's chunk sums (SplitSums), read by the next level
  bool prepared_ = false;
  CudnnConvolution cudnn_;
};

}  // namespace strehl::nn
