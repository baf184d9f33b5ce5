#include "engine/core/fft.h"

#include <fftw3.h>

#include "engine/core/fftw_planner.h"

#ifdef STREHL_WITH_CUDA
#include "engine/core/cuda_check.h"
#endif

namespace strehl {

struct Fft2d::Plan {
  fftwf_plan forward = nullptr, inverse = nullptr;
#ifdef STREHL_WITH_CUDA
  cufftHandle cufft = 0;
  bool has_cufft = false;
#endif
};

Fft2d::Fft2d(const Context& ctx, int batch, int rows, int cols)
    : ctx_(ctx), batch_(batch), rows_(rows), cols_(cols), plan_(std::make_unique<Plan>()) {
  STREHL_REQUIRE(batch > 0 && rows > 0 && cols > 0, "FFT of shape ", batch, " x ", rows, " x ", cols);
  if (ctx.on_gpu()) {
#ifdef STREHL_WITH_CUDA
    int n[2] = {rows, cols};
    STREHL_CUFFT_CHECK(cufftPlanMany(&plan_->cufft, 2, n, nullptr, 1, rows * cols, nullptr, 1, rows * cols, CUFFT_C2C, batch));
    plan_->has_cufft = true;
    STREHL_CUFFT_CHECK(cufftSetStream(plan_->cufft, static_cast<cudaStream_t>(ctx.stream())));
#endif
    return;
  }
  const auto lock = lock_fftw_planner();
  // Plan on a scratch array; execution uses the new-array interface on our 64-byte aligned buffers.
  std::size_t count = static_cast<std::size_t>(batch) * rows * cols;
  fftwf_complex* probe = fftwf_alloc_complex(count);
  int n[2] = {rows, cols};
  plan_->forward = fftwf_plan_many_dft(2, n, batch, probe, nullptr, 1, rows * cols, probe, nullptr, 1, rows * cols,
                                       FFTW_FORWARD, FFTW_ESTIMATE);
  plan_->inverse = fftwf_plan_many_dft(2, n, batch, probe, nullptr, 1, rows * cols, probe, nullptr, 1, rows * cols,
                                       FFTW_BACKWARD, FFTW_ESTIMATE);
  fftwf_free(probe);
  STREHL_REQUIRE(plan_->forward && plan_->inverse, "FFTW could not plan a ", batch, " x ", rows, " x ", cols, " FFT");
}

Fft2d::~Fft2d() {
  if (plan_->forward || plan_->inverse) {  // (CPU plans only)
    const auto lock = lock_fftw_planner();
    if (plan_->forward) fftwf_destroy_plan(plan_->forward);
    if (plan_->inverse) fftwf_destroy_plan(plan_->inverse);
  }
#ifdef STREHL_WITH_CUDA
  if (plan_->has_cufft) cufftDestroy(plan_->cufft);
#endif
}

void Fft2d::forward(cfloat* data) const {
  if (ctx_.on_gpu()) {
#ifdef STREHL_WITH_CUDA
    auto p = reinterpret_cast<cufftComplex*>(data);
    STREHL_CUFFT_CHECK(cufftExecC2C(plan_->cufft, p, p, CUFFT_FORWARD));
#endif
    return;
  }
  auto p = reinterpret_cast<fftwf_complex*>(data);
  fftwf_execute_dft(plan_->forward, p, p);
}

void Fft2d::inverse(cfloat* data) const {
  if (ctx_.on_gpu()) {
#ifdef STREHL_WITH_CUDA
    auto p = reinterpret_cast<cufftComplex*>(data);
    STREHL_CUFFT_CHECK(cufftExecC2C(plan_->cufft, p, p, CUFFT_INVERSE));
#endif
    return;
  }
  auto p = reinterpret_cast<fftwf_complex*>(data);
  fftwf_execute_dft(plan_->inverse, p, p);
}

}  // namespace strehl
