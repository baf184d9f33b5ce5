#include "engine/core/gpu_clocks.h"

#include <sstream>

#ifdef STREHL_WITH_CUDA
#include <cuda_runtime.h>
#include <dlfcn.h>
#endif

namespace strehl {

#ifdef STREHL_WITH_CUDA
namespace {

// NVML comes with the driver (libnvidia-ml.so.1), not with every toolkit install (nvml.h is absent
// from the build machine's), so it is loaded at run time. Its ABI, as far as used here: opaque
// device handles, int return codes (0: success), clock types SM = 1 and MEM = 2.
using NvmlDevice = struct NvmlDeviceOpaque*;
using NvmlInit = int (*)();
using NvmlHandleByBusId = int (*)(const char*, NvmlDevice*);
using NvmlClock = int (*)(NvmlDevice, int, unsigned int*);
constexpr int kNvmlSuccess = 0, kNvmlClockSm = 1, kNvmlClockMem = 2;

}  // namespace
#endif

std::string describe_gpu_clocks(Device device) {
  if (device != Device::cuda) return "";
#ifdef STREHL_WITH_CUDA
  static void* const nvml = dlopen("libnvidia-ml.so.1", RTLD_NOW | RTLD_LOCAL);
  if (!nvml) return "unavailable (the driver's libnvidia-ml.so.1 is not loadable)";
  auto init = reinterpret_cast<NvmlInit>(dlsym(nvml, "nvmlInit_v2"));
  auto by_bus = reinterpret_cast<NvmlHandleByBusId>(dlsym(nvml, "nvmlDeviceGetHandleByPciBusId_v2"));
  auto clock = reinterpret_cast<NvmlClock>(dlsym(nvml, "nvmlDeviceGetClockInfo"));
  auto max_clock = reinterpret_cast<NvmlClock>(dlsym(nvml, "nvmlDeviceGetMaxClockInfo"));
  if (!init || !by_bus || !clock || !max_clock) return "unavailable (NVML lacks a function)";
  int id = 0;
  char bus[64] = {};
  if (cudaGetDevice(&id) != cudaSuccess || cudaDeviceGetPCIBusId(bus, sizeof bus, id) != cudaSuccess)
    return "unavailable (no PCI bus id for the CUDA device)";
  NvmlDevice handle = nullptr;
  unsigned int sm = 0, sm_max = 0, memory = 0;
  if (init() != kNvmlSuccess || by_bus(bus, &handle) != kNvmlSuccess || clock(handle, kNvmlClockSm, &sm) != kNvmlSuccess ||
      max_clock(handle, kNvmlClockSm, &sm_max) != kNvmlSuccess || clock(handle, kNvmlClockMem, &memory) != kNvmlSuccess)
    return "unavailable (an NVML call failed)";
  std::ostringstream s;
  s << "SM " << sm << " MHz (max " << sm_max << "), memory " << memory << " MHz";
  return s.str();
#else
  return "unavailable (built without CUDA)";
#endif
}

}  // namespace strehl
