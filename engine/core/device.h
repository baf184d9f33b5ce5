// Which backend runs the engine: the CUDA GPU when one is present, the CPU otherwise; `--device` overrides.
#pragma once
#include <string>

namespace strehl {

enum class Device { cpu, cuda };

const char* device_name(Device device);
// True when this binary was built with CUDA and a usable GPU is visible.
bool cuda_device_present();
// "auto" picks cuda when present, else cpu. "cuda" without a GPU is an error that says why.
Device resolve_device(const std::string& request);
// One line naming the device, e.g. "cuda: NVIDIA H100 80GB HBM3 (sm_90, 132 SMs)" or "cpu: 2 threads".
std::string describe_device(Device device);

}  // namespace strehl
