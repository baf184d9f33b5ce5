// A device array that carries a loop's state from one frame to the next (the integrator's command
// and delay line, the SAC state history, the held transitions): what a checkpoint must keep for a
// resumed run to go on exactly where the uninterrupted one would. The name is the checkpoint's key.
#pragma once
#include <string>
#include <vector>  // (the callers return lists of them)

#include "engine/core/buffer.h"

namespace strehl {

struct CarriedState {
  std::string name;
  Buffer<float>* buffer;
};

}  // namespace strehl
