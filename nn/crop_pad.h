// Spatial windows between image sizes, e.g. the 40 x 40 actuator map inside the U-Net's 64 x 64
// frame: Crop2d takes a window (its backward zero-pads), ZeroPad2d surrounds with zeros (its
// backward crops). Each is the other's adjoint.
#pragma once
#include "nn/tensor.h"

namespace strehl::nn {

struct Window {
  int top = 0, left = 0, height = 0, width = 0;
};

class Crop2d {
 public:
  explicit Crop2d(Window window) : window_(window) {}
  ConstTensor forward(const Context& ctx, ConstTensor x);
  ConstTensor backward(const Context& ctx, ConstTensor x, ConstTensor dy);

 private:
  Window window_;
  TensorStorage output_, input_grad_;
};

class ZeroPad2d {
 public:
  // Pads `top`/`left` before and enough after to reach height x width.
  explicit ZeroPad2d(Window placement) : placement_(placement) {}
  static ZeroPad2d centred(int pad, int inner_h, int inner_w) {
    return ZeroPad2d({pad, pad, inner_h + 2 * pad, inner_w + 2 * pad});
  }
  ConstTensor forward(const Context& ctx, ConstTensor x);
  ConstTensor backward(const Context& ctx, ConstTensor x, ConstTensor dy);

 private:
  Window placement_;
  TensorStorage output_, input_grad_;
};

}  // namespace strehl::nn
