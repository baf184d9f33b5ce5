// Programmatic dependent launch (Hopper, sm_90): a kernel launched with it may be scheduled while
// the kernel before it on the stream still runs, instead of after that kernel has drained. Each of
// our kernels opens with dependent_kernel_prologue(): it lets the next kernel launch early, then
// waits until every grid it depends on has finished and its writes are visible. The wait comes
// before any memory access, so the order of reads and writes is that of plain launches; what is
// saved is the launch and ramp of each kernel at batch 1, where the critical path is ~70 kernels of
// a few microseconds. Off by default until timed (STREHL_PDL, engine/core/env_switch.h); a kernel
// launched without it skips the wait at no cost. Include only from kernel translation units (*.cu).
#pragma once
#if defined(__CUDACC__)
#include <cuda_runtime.h>

#include <utility>

#include "engine/core/cuda_check.h"
#include "engine/core/env_switch.h"

namespace strehl {

// The prologue's two halves, for a kernel with work to start between them that reads nothing an earlier kernel
// may still be writing (the streamed product's L2 prefetch of its weights: nn/streamed_gemm.cu).
__device__ __forceinline__ void dependent_kernel_release() {
#if defined(__CUDA_ARCH__) && __CUDA_ARCH__ >= 900
  asm volatile("griddepcontrol.launch_dependents;" ::: "memory");
#endif
}
__device__ __forceinline__ void dependent_kernel_wait() {
#if defined(__CUDA_ARCH__) && __CUDA_ARCH__ >= 900
  asm volatile("griddepcontrol.wait;" ::: "memory");
#endif
}
__device__ __forceinline__ void dependent_kernel_prologue() {
  dependent_kernel_release();
  dependent_kernel_wait();
}

// Hopper: ask L2 for `bytes` (a multiple of 16) from p (16-byte aligned), without waiting for them. Only a hint that
// fills L2, the device's point of coherence, so a dependent kernel may issue it before its wait even for memory the
// kernel ahead writes: what is read after the wait is what that kernel wrote.
__device__ __forceinline__ void prefetch_to_l2(const void* p, unsigned bytes) {
#if defined(__CUDA_ARCH__) && __CUDA_ARCH__ >= 900
  asm volatile("cp.async.bulk.prefetch.L2.global [%0], %1;" ::"l"(p), "r"(bytes) : "memory");
#endif
}

// prefetch_to_l2() of the 16-byte-aligned inside of [p, p + bytes): nothing where that is empty.
__device__ __forceinline__ void prefetch_inside_to_l2(const void* p, size_t bytes) {
  const uintptr_t begin = (reinterpret_cast<uintptr_t>(p) + 15) / 16 * 16;
  const uintptr_t end = (reinterpret_cast<uintptr_t>(p) + bytes) / 16 * 16;
  if (end > begin) prefetch_to_l2(reinterpret_cast<const void*>(begin), unsigned(end - begin));
}

inline bool dependent_launch_enabled() {
  static const bool enabled = env_switch(kDependentLaunch);
  return enabled;
}

// kernel<<<grid, block, shared_bytes, stream>>>(args...), as a programmatic dependent launch where `dependent`.
// The kernel must call dependent_kernel_prologue() first, in every thread (or its two halves, with only reads of
// memory no earlier kernel writes between them).
template <class... Params, class... Args>
void launch_maybe_dependent(bool dependent, void (*kernel)(Params...), dim3 grid, dim3 block, size_t shared_bytes,
                            cudaStream_t stream, Args&&... args) {
  cudaLaunchAttribute attribute{};
  attribute.id = cudaLaunchAttributeProgrammaticStreamSerialization;
  attribute.val.programmaticStreamSerializationAllowed = 1;
  cudaLaunchConfig_t config{};
  config.gridDim = grid;
  config.blockDim = block;
  config.dynamicSmemBytes = shared_bytes;
  config.stream = stream;
  config.attrs = &attribute;
  config.numAttrs = dependent ? 1 : 0;  // none: a plain launch
  STREHL_CUDA_CHECK(cudaLaunchKernelEx(&config, kernel, std::forward<Args>(args)...));
  STREHL_LAUNCH_CHECK();
}

// launch_maybe_dependent() as a programmatic dependent launch where STREHL_PDL is on.
template <class... Params, class... Args>
void launch_dependent(void (*kernel)(Params...), dim3 grid, dim3 block, size_t shared_bytes, cudaStream_t stream,
                      Args&&... args) {
  launch_maybe_dependent(dependent_launch_enabled(), kernel, grid, block, shared_bytes, stream,
                         std::forward<Args>(args)...);
}

}  // namespace strehl
#endif
