// The GPU's clocks as the driver reports them now (the SM clock against its maximum, and the memory
// clock), for the benchmarks' headers and CSVs: a median means little without them (an H100 runs
// anywhere from its base to its boost clock unless the clocks are locked).
#pragma once
#include <string>

#include "engine/core/device.h"

namespace strehl {

// "SM 1980 MHz (max 1980), memory 2619 MHz" for the current CUDA device; on the CPU an empty string;
// "unavailable (...)" with the reason when the driver's NVML cannot be asked.
std::string describe_gpu_clocks(Device device);

}  // namespace strehl
