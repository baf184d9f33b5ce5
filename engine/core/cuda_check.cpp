#ifdef STREHL_WITH_CUDA
#include "engine/core/cuda_check.h"

namespace strehl {

const char* cufft_result_name(cufftResult r) {
  switch (r) {
    case CUFFT_INVALID_PLAN: return "invalid plan";
    case CUFFT_ALLOC_FAILED: return "allocation failed (GPU memory)";
    case CUFFT_INVALID_VALUE: return "invalid value";
    case CUFFT_INTERNAL_ERROR: return "internal error";
    case CUFFT_EXEC_FAILED: return "execution failed";
    case CUFFT_SETUP_FAILED: return "setup failed";
    case CUFFT_INVALID_SIZE: return "invalid size";
    default: return "cuFFT failure";
  }
}

const char* cublas_status_name(cublasStatus_t s) { return cublasGetStatusString(s); }

}  // namespace strehl
#endif
