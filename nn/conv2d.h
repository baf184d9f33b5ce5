// 2-D convolution (PyTorch nn.Conv2d, NCHW, cross-correlation, square kernel, symmetric padding).
// y[n,o] = sum_c w[o,c] * x[n,c] + b[o].  Gradients: dx = conv^T(dy, w); dw[o,c] += x[n,c] (*) dy[n,o];
// db[o] += sum dy[n,o]. GPU: cuDNN. CPU: im2col of the whole batch, one GEMM, a permute to NCHW.
#pragma once
#include <string>

#include "nn/cudnn_convolution.h"
#include "nn/layer.h"
#include "nn/parameter_slab.h"
#include "nn/tensor.h"

namespace strehl::nn {

struct Conv2dConfig {
  int in_channels = 1, out_channels = 1, kernel = 3, stride = 1, padding = 0;
  bool bias = true;
  Initialiser weight_init = Initialiser::xavier_uniform();
  Initialiser bias_init = Initialiser::zeros();
  bool tf32 = false;  // GPU only: TF32 tensor cores (the CPU path is always fp32)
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
  const Conv2dConfig& config() const { return config_; }

 private:
  void check_input(Dims x) const;
  ConvolutionShape shape(Dims x) const;
  ParameterSlab& slab_;
  Conv2dConfig config_;
  int weight_ = -1, bias_ = -1;
  TensorStorage output_, input_grad_;
  CudnnConvolution cudnn_;
};

}  // namespace strehl::nn
