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

__device__ __forceinline__ void dependent_kernel_prologue() {
#if defined(__CUDA_ARCH__) && __CUDA_ARCH__ >= 900
  asm volatile("griddepcontrol.launch_dependents;" ::: "memory");
  asm volatile("griddepcontrol.wait;" ::: "memory");
#endif
}

inline bool dependent_launch_enabled() {
  static const bool enabled = env_switch(kDependentLaunch);
  return enabled;
}

// kernel<<<grid, block, shared_bytes, stream>>>(args...), as a programmatic dependent launch where
// STREHL_PDL is on. The kernel must call dependent_kernel_prologue() first, in every thread.
template <class... Params, class... Args>
void launch_dependent(void (*kernel)(Params...), dim3 grid, dim3 block, size_t shared_bytes, cudaStream_t stream,
                      Args&&... args) {
  cudaLaunchAttribute attribute{};
  attribute.id = cudaLaunchAttributeProgrammaticStreamSerialization;
  attribute.val.programmaticStreamSerializationAllowed = 1;
  cudaLaunchConfig_t config{};
  config.gridDim = grid;
  config.blockDim = block;
  config.dynamicSmemBytes = shared_bytes;
  config.stream = stream;
  config.attrs = &attribute;
  config.numAttrs = dependent_launch_enabled() ? 1 : 0;  // none: a plain launch
  STREHL_CUDA_CHECK(cudaLaunchKernelEx(&config, kernel, std::forward<Args>(args)...));
  STREHL_LAUNCH_CHECK();
}

}  // namespace strehl
#endif
