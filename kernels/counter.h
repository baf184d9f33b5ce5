// A frame counter that lives on the device, advanced by a one-thread kernel, so that work captured
// in a CUDA graph sees a new value on every replay.
#pragma once
#include <cstdint>

#include "engine/core/context.h"

namespace strehl {

void increment_counter(const Context& ctx, uint64_t* counter);
void add_to_counter(const Context& ctx, uint64_t* counter, uint64_t count);

}  // namespace strehl
