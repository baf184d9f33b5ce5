// A convolution on cuDNN (legacy API): descriptors, and the forward / backward-data / backward-filter
// algorithms chosen once per shape by cuDNN's heuristics (or, with `measured`, by timing every
// algorithm once: cudnnFind*), cached for the last few shapes (a network
// that acts at batch 1 and trains at batch 256 alternates between two). Strict fp32 (FMA math, no TF32) by default so that the GPU matches the CPU oracle to 1e-4;
// ConvolutionShape::tf32 opts into TF32 tensor cores (10-bit mantissa products) for speed.
// Conv2d uses it directly; ConvTranspose2d uses the same convolution read backwards. Only
// deterministic algorithms are chosen (the same bits on every run and graph replay; cuDNN's backward
// algorithms 0 use atomics).
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "nn/tensor.h"

namespace strehl::nn {

struct ConvolutionShape {
  Dims input;              // x of the convolution, NCHW
  int out_channels, kernel_h, kernel_w, stride, padding;
  bool tf32 = false;      // allow TF32 tensor-core algorithms (else strict fp32 FMA)
  bool nhwc = false;      // x, y and w stored channels-last (NHWC, KRSC); the layers use NCHW
  bool measured = false;  // choose the algorithms by timing them (cudnnFind*) instead of heuristics
  // x, y, w and their gradients in bfloat16, products summed in fp32 on bf16 tensor cores (NHWC only)
  bool bf16 = false;
  Dims output() const {
    return {input.n, out_channels, (input.h + 2 * padding - kernel_h) / stride + 1,
            (input.w + 2 * padding - kernel_w) / stride + 1};
  }
  bool operator==(const ConvolutionShape& o) const {
    return input == o.input && out_channels == o.out_channels && kernel_h == o.kernel_h &&
           kernel_w == o.kernel_w && stride == o.stride && padding == o.padding && tf32 == o.tf32 &&
           nhwc == o.nhwc && measured == o.measured && bf16 == o.bf16;
  }
};

class CudnnConvolution {
 public:
  CudnnConvolution();
  ~CudnnConvolution();
  CudnnConvolution(const CudnnConvolution&) = delete;
  CudnnConvolution& operator=(const CudnnConvolution&) = delete;

  // Makes the plan of this shape current, building it only for a shape not among the cached ones.
  void prepare(const Context& ctx, const ConvolutionShape& shape);
  // The tensors below are floats, or bfloat16 (bfloat16_bits) for a bf16 shape.
  // y = beta y + conv(x, w); weight is (out_channels, input.c, kh, kw).
  void forward(const Context& ctx, const void* x, const void* w, void* y, float beta) const;
  // y = max(conv(x, w) + bias, 0), bias of out_channels, in one cuDNN call
  // (cudnnConvolutionBiasActivationForward: bias and ReLU in the convolution's epilogue, saving a pass
  // over y). Returns false, doing nothing, where that is off (fused_relu_passes(), channel_bias.h) and
  // for bf16 shapes. Floats only.
  bool forward_bias_relu(const Context& ctx, const float* x, const float* w, const float* bias, float* y) const;
  // dx = beta dx + conv^T(dy, w)
  void backward_data(const Context& ctx, const void* w, const void* dy, void* dx, float beta) const;
  // dw = beta dw + correlation of x with dy
  void backward_filter(const Context& ctx, const void* x, const void* dy, void* dw, float beta) const;
  // The current plan's algorithms and workspace bytes (forward, backward-data, backward-filter), for benchmarks.
  std::string describe() const;

 private:
  struct Plan;
  static constexpr size_t kCachedShapes = 4;
  std::vector<std::unique_ptr<Plan>> plans_;  // most recently used last
  Plan* plan_ = nullptr;                      // the current one
};

}  // namespace strehl::nn
