// Batched 1-D complex FFTs with an explicit stride and distance on each side (unnormalised,
// forward = exp(-i...)): cuFFT on the GPU, FFTW on the CPU. Pruned and separable transforms (row
// FFTs over a few rows, column FFTs over a few columns, in place or out of place) are built from it.
#pragma once
#include <cstdint>
#include <memory>

#include "engine/core/buffer.h"

namespace strehl {

// Where the values of a batch of transforms sit: element k of transform b is at b * distance + k * stride.
struct FftLayout {
  int64_t stride = 1;
  int64_t distance = 0;
};

enum class FftPlacement { in_place, out_of_place };

class Fft1d {
 public:
  // `batch` transforms of `length` points. In place, input and output layouts must be equal and the
  // transform is called with in == out; out of place, the arrays must not overlap and the input is
  // left unchanged (C2C on both backends), so zero padding written once stays.
  Fft1d(const Context& ctx, int length, int batch, FftLayout input, FftLayout output, FftPlacement placement);
  ~Fft1d();
  Fft1d(const Fft1d&) = delete;
  Fft1d& operator=(const Fft1d&) = delete;

  // `in` and `out` are buffer starts (64-byte aligned on the CPU) holding at least input_extent()
  // and output_extent() values.
  void forward(const cfloat* in, cfloat* out) const;
  void inverse(const cfloat* in, cfloat* out) const;

  int length() const { return length_; }
  int batch() const { return batch_; }
  int64_t input_extent() const { return extent(input_); }
  int64_t output_extent() const { return extent(output_); }

 private:
  int64_t extent(const FftLayout& layout) const { return (batch_ - 1) * layout.distance + (length_ - 1) * layout.stride + 1; }
  void execute(const cfloat* in, cfloat* out, int direction) const;
  const Context& ctx_;
  int length_, batch_;
  FftLayout input_, output_;
  FftPlacement placement_;
  struct Plan;
  std::unique_ptr<Plan> plan_;
};

}  // namespace strehl
