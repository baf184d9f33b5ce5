// NCHW float32 activations: a 4-D shape, non-owning views passed between layers, and the owning
// activation buffer a layer keeps for its output (regrown only when the batch shape grows, so a
// training loop with a fixed batch allocates nothing after its first step).
#pragma once
#include <cstdint>
#include <string>

#include "engine/core/buffer.h"

namespace strehl::nn {

struct Dims {
  int n = 0, c = 0, h = 0, w = 0;
  int64_t count() const { return int64_t(n) * c * h * w; }
  int64_t plane() const { return int64_t(h) * w; }
  bool operator==(const Dims& o) const { return n == o.n && c == o.c && h == o.h && w == o.w; }
  bool operator!=(const Dims& o) const { return !(*this == o); }
  std::string str() const {
    return "(" + std::to_string(n) + " x " + std::to_string(c) + " x " + std::to_string(h) + " x " +
           std::to_string(w) + ")";
  }
};

struct ConstTensor {
  const float* data = nullptr;
  Dims dims;
};

struct Tensor {
  float* data = nullptr;
  Dims dims;
  operator ConstTensor() const { return {data, dims}; }
};

// Owning storage for one activation (or gradient) of a layer, of element type T with its view types
// (float: Tensor / ConstTensor; nn/bf16_activations.h: the bfloat16 ones).
template <class T, class View, class ConstView>
class BasicTensorStorage {
 public:
  View resize(const Context& ctx, Dims dims) {
    if (storage_.empty() || storage_.size() < dims.count()) storage_ = Buffer<T>(ctx, {dims.count()});
    dims_ = dims;
    return view();
  }
  View view() { return {storage_.data(), dims_}; }
  ConstView view() const { return {storage_.data(), dims_}; }
  const Dims& dims() const { return dims_; }

 private:
  Buffer<T> storage_;
  Dims dims_;
};

using TensorStorage = BasicTensorStorage<float, Tensor, ConstTensor>;

}  // namespace strehl::nn
