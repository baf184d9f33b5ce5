// Owning device buffers (move-only: a copy is explicit, to prevent performance accidents) and the
// small views passed into kernels. Per-environment arrays put the environment index first.
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "engine/core/context.h"
#include "engine/core/error.h"

namespace strehl {

struct Shape {
  std::vector<int64_t> dims;
  Shape() = default;
  Shape(std::initializer_list<int64_t> d) : dims(d) {}
  explicit Shape(std::vector<int64_t> d) : dims(std::move(d)) {}
  int64_t count() const {
    int64_t n = 1;
    for (auto d : dims) n *= d;
    return n;
  }
  int rank() const { return static_cast<int>(dims.size()); }
  int64_t operator[](int i) const { return dims.at(i); }
  bool operator==(const Shape& o) const { return dims == o.dims; }
  std::string str() const {
    std::string s = "(";
    for (size_t i = 0; i < dims.size(); ++i) s += (i ? " x " : "") + std::to_string(dims[i]);
    return s + ")";
  }
};

template <class T>
class Buffer {
 public:
  Buffer() = default;
  Buffer(const Context& ctx, Shape shape) : ctx_(&ctx), shape_(std::move(shape)) {
    data_ = static_cast<T*>(ctx.allocate(static_cast<std::size_t>(shape_.count()) * sizeof(T)));  // (size() is 0 until then)
  }
  static Buffer zeros(const Context& ctx, Shape shape) {
    Buffer b(ctx, std::move(shape));
    b.fill_zero();
    return b;
  }
  static Buffer from_host(const Context& ctx, Shape shape, const std::vector<T>& host) {
    Buffer b(ctx, std::move(shape));
    b.upload(host);
    return b;
  }
  ~Buffer() { reset(); }
  Buffer(const Buffer&) = delete;
  Buffer& operator=(const Buffer&) = delete;
  Buffer(Buffer&& o) noexcept { swap(o); }
  Buffer& operator=(Buffer&& o) noexcept {
    if (this != &o) {
      reset();
      swap(o);
    }
    return *this;
  }

  T* data() { return data_; }
  const T* data() const { return data_; }
  const Shape& shape() const { return shape_; }
  // 0 when nothing is held: a default Buffer's empty Shape counts 1 (a scalar), and a caller that
  // (re)allocates on `size() != n` must not take it for one allocated element.
  int64_t size() const { return data_ ? shape_.count() : 0; }
  std::size_t bytes() const { return static_cast<std::size_t>(size()) * sizeof(T); }
  bool empty() const { return data_ == nullptr; }
  const Context& context() const { return *ctx_; }

  void fill_zero() { ctx_->fill_zero(data_, bytes()); }
  void upload(const std::vector<T>& host) {
    STREHL_REQUIRE(static_cast<int64_t>(host.size()) == size(), "upload of ", host.size(),
                   " values into a buffer of shape ", shape_.str());
    ctx_->copy_to_device(data_, host.data(), bytes());
  }
  std::vector<T> download() const {
    std::vector<T> host(static_cast<std::size_t>(size()));
    ctx_->copy_to_host(host.data(), data_, bytes());
    return host;
  }
  Buffer clone() const {
    Buffer b(*ctx_, shape_);
    ctx_->copy_on_device(b.data_, data_, bytes());
    return b;
  }
  void copy_from(const Buffer& other) {
    STREHL_REQUIRE(other.shape_ == shape_, "copy between shapes ", other.shape_.str(), " and ", shape_.str());
    ctx_->copy_on_device(data_, other.data_, bytes());
  }

 private:
  void reset() {
    if (data_) ctx_->release(data_);
    data_ = nullptr;
  }
  void swap(Buffer& o) {
    std::swap(ctx_, o.ctx_);
    std::swap(data_, o.data_);
    std::swap(shape_, o.shape_);
  }
  const Context* ctx_ = nullptr;
  T* data_ = nullptr;
  Shape shape_;
};

// Complex float laid out as cufftComplex / fftwf_complex / float2.
struct alignas(8) cfloat {
  float re, im;
};

}  // namespace strehl
