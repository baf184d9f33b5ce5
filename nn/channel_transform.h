// A per-channel transform folded into a kernel that already touches every value: the eval BatchNorm,
// a bias and an activation applied on the way in (im2col, the concat of a transposed convolution's
// input) or out (col2im). The U-Net's fused inference forward (unet.h) runs its layers this way,
// with the same arithmetic as the separate kernels (BatchNorm2d eval, add_channel_bias, the
// ElementwiseActivation forwards), so that both forwards give the same bits.
#pragma once

#if defined(__CUDACC__)
#define STREHL_TRANSFORM_HD __host__ __device__
#else
#define STREHL_TRANSFORM_HD
#include <cmath>
#endif

namespace strehl::nn {

enum class PointwiseOp { identity, relu, leaky_relu, tanh };

struct ChannelTransform {
  // Eval BatchNorm (mean null: none): (v - mean) / sqrt(var + eps) * gamma + beta.
  const float *mean = nullptr, *var = nullptr, *gamma = nullptr, *beta = nullptr;
  float eps = 0.f;
  const float* bias = nullptr;  // then + bias (null: none)
  PointwiseOp op = PointwiseOp::identity;
  float slope = 0.f;  // leaky_relu

  ChannelTransform with_op(PointwiseOp o, float s = 0.f) const {
    ChannelTransform t = *this;
    t.op = o, t.slope = s;
    return t;
  }
  bool is_identity() const { return !mean && !bias && op == PointwiseOp::identity; }

  STREHL_TRANSFORM_HD float operator()(int c, float v) const {
    // The multiply-add fused explicitly, so that CPU and GPU give the same bits: nvcc contracts
    // `* gamma + beta` into an FMA and the host compiler does not, and a one-ulp difference here became
    // a bf16 rounding step of the implicit convolution's inputs (1e-4 on an H100, nnImplicitGpu).
    if (mean) v = fmaf((v - mean[c]) / sqrtf(var[c] + eps), gamma[c], beta[c]);
    if (bias) v += bias[c];
    return pointwise(op, slope, v);
  }
  STREHL_TRANSFORM_HD static float pointwise(PointwiseOp op, float slope, float v) {
    switch (op) {
      case PointwiseOp::identity: return v;
      case PointwiseOp::relu: return v > 0.f ? v : 0.f;
      case PointwiseOp::leaky_relu: return v > 0.f ? v : slope * v;
      case PointwiseOp::tanh: return tanhf(v);
    }
    return v;
  }

  // The transform of one channel, its constants read (and the BatchNorm's square root taken) once: for a kernel
  // that transforms many values of a channel, where the compiler must reload them after each store it cannot
  // prove apart from them. The same arithmetic as operator() (which stays as it is: the streamed product's
  // gathers compile to other registers through this form).
  struct OfChannel {
    bool batch_norm = false, add_bias = false;
    float mean = 0.f, root = 1.f, gamma = 1.f, beta = 0.f, bias = 0.f;
    PointwiseOp op = PointwiseOp::identity;
    float slope = 0.f;
    STREHL_TRANSFORM_HD float operator()(float v) const {
      if (batch_norm) v = fmaf((v - mean) / root, gamma, beta);
      if (add_bias) v += bias;
      return pointwise(op, slope, v);
    }
  };
  STREHL_TRANSFORM_HD OfChannel channel(int c) const {
    OfChannel t;
    t.op = op, t.slope = slope;
    if (mean) t.batch_norm = true, t.mean = mean[c], t.root = sqrtf(var[c] + eps), t.gamma = gamma[c], t.beta = beta[c];
    if (bias) t.add_bias = true, t.bias = bias[c];
    return t;
  }
};

}  // namespace strehl::nn
