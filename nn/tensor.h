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

// Owning storage for one activation (or gradient) of a layer.
class TensorStorage {
 public:
  Tensor resize(const Context& ctx, Dims dims) {
    if (storage_.empty() || storage_.size() < dims.count()) storage_ = Buffer<float>(ctx, {dims.count()});
    dims_ = dims;
    return view();
  }
  Tensor view() { return {storage_.data(), dims_}; }
  ConstTensor view() const { return {storage_.data(), dims_}; }
  const Dims& dims() const { return dims_; }

 private:
  Buffer<float> storage_;
  Dims dims_;
};

}  // namespace strehl::nn
