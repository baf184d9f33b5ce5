// Batched in-place 2-D complex FFTs (unnormalised, forward = exp(-i...)): cuFFT on the GPU, FFTW on
// the CPU. A plan is built once per shape and reused every frame.
#pragma once
#include <memory>

#include "engine/core/buffer.h"

namespace strehl {

class Fft2d {
 public:
  // `batch` row-major arrays of rows x cols complex values, contiguous.
  Fft2d(const Context& ctx, int batch, int rows, int cols);
  ~Fft2d();
  Fft2d(const Fft2d&) = delete;
  Fft2d& operator=(const Fft2d&) = delete;

  void forward(cfloat* data) const;
  void inverse(cfloat* data) const;
  int batch() const { return batch_; }
  int rows() const { return rows_; }
  int cols() const { return cols_; }

 private:
  const Context& ctx_;
  int batch_, rows_, cols_;
  struct Plan;
  std::unique_ptr<Plan> plan_;
};

}  // namespace strehl
