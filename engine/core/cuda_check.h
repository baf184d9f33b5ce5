// Checked calls into the CUDA runtime and libraries (cuDNN where built with it). Only included by code
// built with STREHL_WITH_CUDA.
#pragma once
#include <cublas_v2.h>
#include <cuda_runtime.h>
#include <cufft.h>
#ifdef STREHL_WITH_CUDNN
#include <cudnn.h>
#endif

#include "engine/core/error.h"

namespace strehl {
const char* cufft_result_name(cufftResult r);
const char* cublas_status_name(cublasStatus_t s);
}  // namespace strehl

#define STREHL_CUDA_CHECK(call)                                                                       \
  do {                                                                                                \
    cudaError_t strehl_e = (call);                                                                    \
    if (strehl_e != cudaSuccess)                                                                      \
      ::strehl::throw_call_error("CUDA", strehl_e, cudaGetErrorString(strehl_e), #call, __FILE__, __LINE__); \
  } while (0)

#define STREHL_CUFFT_CHECK(call)                                                                      \
  do {                                                                                                \
    cufftResult strehl_r = (call);                                                                    \
    if (strehl_r != CUFFT_SUCCESS)                                                                    \
      ::strehl::throw_call_error("cuFFT", strehl_r, ::strehl::cufft_result_name(strehl_r), #call, __FILE__, __LINE__); \
  } while (0)

#define STREHL_CUBLAS_CHECK(call)                                                                     \
  do {                                                                                                \
    cublasStatus_t strehl_s = (call);                                                                 \
    if (strehl_s != CUBLAS_STATUS_SUCCESS)                                                            \
      ::strehl::throw_call_error("cuBLAS", strehl_s, ::strehl::cublas_status_name(strehl_s), #call, __FILE__, __LINE__); \
  } while (0)

#ifdef STREHL_WITH_CUDNN
#define STREHL_CUDNN_CHECK(call)                                                                      \
  do {                                                                                                \
    cudnnStatus_t strehl_d = (call);                                                                  \
    if (strehl_d != CUDNN_STATUS_SUCCESS)                                                             \
      ::strehl::throw_call_error("cuDNN", strehl_d, cudnnGetErrorString(strehl_d), #call, __FILE__, __LINE__); \
  } while (0)
#endif

// After a kernel launch: catch launch-configuration errors at once; a debug build also synchronises
// so an asynchronous fault is reported at the launch that caused it.
#ifdef NDEBUG
#define STREHL_LAUNCH_CHECK() STREHL_CUDA_CHECK(cudaGetLastError())
#else
#define STREHL_LAUNCH_CHECK()                 \
  do {                                        \
    STREHL_CUDA_CHECK(cudaGetLastError());    \
    STREHL_CUDA_CHECK(cudaDeviceSynchronize()); \
  } while (0)
#endif
