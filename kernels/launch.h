// One function, two drivers: per-element arithmetic is a __host__ __device__ functor; for_each runs
// it as a grid-stride CUDA kernel on the context's stream, or as an OpenMP loop on the CPU.
// Include this only from kernel translation units (*.cu), which nvcc compiles when CUDA is on.
#pragma once
#include <cstdint>

#include "engine/core/context.h"
#include "engine/core/error.h"

#if defined(__CUDACC__)
#include <cuda_runtime.h>

#include "engine/core/cuda_check.h"
#include "kernels/dependent_launch.h"
#define STREHL_HD __host__ __device__
#else
#define STREHL_HD
#endif

namespace strehl {

#if defined(__CUDACC__)
template <class F>
__global__ void for_each_kernel(int64_t n, F f) {
  dependent_kernel_prologue();
  for (int64_t i = blockIdx.x * int64_t(blockDim.x) + threadIdx.x; i < n; i += int64_t(gridDim.x) * blockDim.x) f(i);
}
#endif

template <class F>
void for_each(const Context& ctx, int64_t n, F f) {
  if (n <= 0) return;
  if (ctx.on_gpu()) {
#if defined(__CUDACC__)
    constexpr int threads = 256;
    int64_t blocks = (n + threads - 1) / threads;
    if (blocks > 65535 * 8) blocks = 65535 * 8;
    static const bool dependent = dependent_launch_enabled() || env_switch(kDependentElementwise);
    launch_maybe_dependent(dependent, for_each_kernel<F>, dim3(static_cast<unsigned>(blocks)), dim3(threads), 0,
                           static_cast<cudaStream_t>(ctx.stream()), n, f);
#else
    fail("internal: a GPU launch from a translation unit compiled without CUDA");
#endif
    return;
  }
  // Loops under 4096 elements run on one thread: an OpenMP barrier costs microseconds (a time slice
  // when the cores are shared), more than a few thousand element functions.
#pragma omp parallel for schedule(static) if (n >= 4096)
  for (int64_t i = 0; i < n; ++i) f(i);
}

}  // namespace strehl
