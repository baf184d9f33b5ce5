#include "engine/core/device.h"

#include <omp.h>

#include <sstream>

#include "engine/core/error.h"
#ifdef STREHL_WITH_CUDA
#include "engine/core/cuda_check.h"
#endif

namespace strehl {

const char* device_name(Device device) { return device == Device::cuda ? "cuda" : "cpu"; }

bool cuda_device_present() {
#ifdef STREHL_WITH_CUDA
  int count = 0;
  if (cudaGetDeviceCount(&count) != cudaSuccess) {
    cudaGetLastError();  // clear the sticky "no driver" error
    return false;
  }
  return count > 0;
#else
  return false;
#endif
}

Device resolve_device(const std::string& request) {
  if (request == "auto") return cuda_device_present() ? Device::cuda : Device::cpu;
  if (request == "cpu") return Device::cpu;
  if (request == "cuda") {
#ifndef STREHL_WITH_CUDA
    fail("--device cuda: this strehl was built without CUDA (rebuild with -DSTREHL_CUDA=ON)");
#else
    if (!cuda_device_present()) fail("--device cuda: no CUDA GPU is visible on this machine (use --device cpu)");
    return Device::cuda;
#endif
  }
  fail("device '", request, "' is not known; allowed: auto, cpu, cuda");
}

std::string describe_device(Device device) {
  std::ostringstream s;
  if (device == Device::cpu) {
    s << "cpu: " << omp_get_max_threads() << " threads";
    return s.str();
  }
#ifdef STREHL_WITH_CUDA
  int id = 0;
  cudaDeviceProp p{};
  STREHL_CUDA_CHECK(cudaGetDevice(&id));
  STREHL_CUDA_CHECK(cudaGetDeviceProperties(&p, id));
  s << "cuda: " << p.name << " (sm_" << p.major << p.minor << ", " << p.multiProcessorCount << " SMs, "
    << (p.totalGlobalMem >> 20) << " MiB)";
#endif
  return s.str();
}

}  // namespace strehl
