#include "engine/core/fft1d.h"

#include <fftw3.h>

#include <climits>

#include "engine/core/fftw_planner.h"

#ifdef STREHL_WITH_CUDA
#include "engine/core/cuda_check.h"
#endif

namespace strehl {

struct Fft1d::Plan {
  fftwf_plan forward = nullptr, inverse = nullptr;
#ifdef STREHL_WITH_CUDA
  cufftHandle cufft = 0;
  bool has_cufft = false;
#endif
};

namespace {
bool fits_int(int64_t v) { return v >= 0 && v <= INT_MAX; }
}  // namespace

Fft1d::Fft1d(const Context& ctx, int length, int batch, FftLayout input, FftLayout output, FftPlacement placement)
    : ctx_(ctx), length_(length), batch_(batch), input_(input), output_(output), placement_(placement),
      plan_(std::make_unique<Plan>()) {
  STREHL_REQUIRE(length > 0 && batch > 0, "1-D FFT of ", batch, " x ", length, " points");
  STREHL_REQUIRE(input.stride > 0 && output.stride > 0 && input.distance >= 0 && output.distance >= 0,
                 "1-D FFT strides must be positive and distances non-negative (input ", input.stride, "/",
                 input.distance, ", output ", output.stride, "/", output.distance, ")");
  STREHL_REQUIRE(placement == FftPlacement::out_of_place ||
                     (input.stride == output.stride && input.distance == output.distance),
                 "an in-place 1-D FFT needs the same input and output layout");
  STREHL_REQUIRE(fits_int(input.stride) && fits_int(input.distance) && fits_int(output.stride) &&
                     fits_int(output.distance) && fits_int(input_extent()) && fits_int(output_extent()),
                 "1-D FFT of ", batch, " x ", length, " points spans more than 2^31 values (fewer environments?)");
  int n[1] = {length};
  if (ctx.on_gpu()) {
#ifdef STREHL_WITH_CUDA
    // inembed/onembed must be non-null for cuFFT to honour the strides (rank 1: their value is unused).
    STREHL_CUFFT_CHECK(cufftPlanMany(&plan_->cufft, 1, n, n, int(input.stride), int(input.distance), n,
                                     int(output.stride), int(output.distance), CUFFT_C2C, batch));
    plan_->has_cufft = true;
    STREHL_CUFFT_CHECK(cufftSetStream(plan_->cufft, static_cast<cudaStream_t>(ctx.stream())));
#endif
    return;
  }
  const auto lock = lock_fftw_planner();
  // Plan on scratch arrays (FFTW_ESTIMATE does not touch them); execution uses the new-array
  // interface on our 64-byte aligned buffers.
  const bool in_place = placement == FftPlacement::in_place;
  fftwf_complex* probe_in = fftwf_alloc_complex(static_cast<std::size_t>(input_extent()));
  fftwf_complex* probe_out = in_place ? probe_in : fftwf_alloc_complex(static_cast<std::size_t>(output_extent()));
  STREHL_REQUIRE(probe_in && probe_out, "out of host memory planning a ", batch, " x ", length, " FFT");
  const unsigned flags = FFTW_ESTIMATE | (in_place ? 0u : unsigned(FFTW_PRESERVE_INPUT));
  plan_->forward = fftwf_plan_many_dft(1, n, batch, probe_in, nullptr, int(input.stride), int(input.distance), probe_out,
                                       nullptr, int(output.stride), int(output.distance), FFTW_FORWARD, flags);
  plan_->inverse = fftwf_plan_many_dft(1, n, batch, probe_in, nullptr, int(input.stride), int(input.distance), probe_out,
                                       nullptr, int(output.stride), int(output.distance), FFTW_BACKWARD, flags);
  if (!in_place) fftwf_free(probe_out);
  fftwf_free(probe_in);
  STREHL_REQUIRE(plan_->forward && plan_->inverse, "FFTW could not plan a ", batch, " x ", length,
                 "-point FFT (strides ", input.stride, "/", output.stride, ", distances ", input.distance, "/",
                 output.distance, ")");
}

Fft1d::~Fft1d() {
  if (plan_->forward || plan_->inverse) {  // (CPU plans only)
    const auto lock = lock_fftw_planner();
    if (plan_->forward) fftwf_destroy_plan(plan_->forward);
    if (plan_->inverse) fftwf_destroy_plan(plan_->inverse);
  }
#ifdef STREHL_WITH_CUDA
  if (plan_->has_cufft) cufftDestroy(plan_->cufft);
#endif
}

void Fft1d::forward(const cfloat* in, cfloat* out) const { execute(in, out, -1); }
void Fft1d::inverse(const cfloat* in, cfloat* out) const { execute(in, out, +1); }

void Fft1d::execute(const cfloat* in, cfloat* out, int direction) const {
  STREHL_REQUIRE(placement_ == FftPlacement::in_place ? in == out : in != out,
                 "a 1-D FFT planned ", placement_ == FftPlacement::in_place ? "in place" : "out of place",
                 " was called ", in == out ? "in place" : "out of place");
  // Neither backend writes to the input of an out-of-place C2C transform: the cast only fits the C APIs.
  auto* source = const_cast<cfloat*>(in);
  if (ctx_.on_gpu()) {
#ifdef STREHL_WITH_CUDA
    STREHL_CUFFT_CHECK(cufftExecC2C(plan_->cufft, reinterpret_cast<cufftComplex*>(source),
                                    reinterpret_cast<cufftComplex*>(out), direction < 0 ? CUFFT_FORWARD : CUFFT_INVERSE));
#endif
    return;
  }
  auto* i = reinterpret_cast<fftwf_complex*>(source);
  auto* o = reinterpret_cast<fftwf_complex*>(out);
  STREHL_REQUIRE(fftwf_alignment_of(reinterpret_cast<float*>(i)) == 0 && fftwf_alignment_of(reinterpret_cast<float*>(o)) == 0,
                 "FFTW new-array execution needs SIMD-aligned buffer starts");
  fftwf_execute_dft(direction < 0 ? plan_->forward : plan_->inverse, i, o);
}

}  // namespace strehl
