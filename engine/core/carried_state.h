// A device array that carries a loop's state from one frame to the next (the integrator's command
// and delay line, the SAC state history, the held transitions): what a checkpoint must keep for a
// resumed run to go on exactly where the uninterrupted one would. Names are the checkpoint's keys.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace strehl {

struct CarriedState {
  std::string name;
  float* data;                  // device (the context's side)
  std::vector<int64_t> shape;   // C order
};

}  // namespace strehl
