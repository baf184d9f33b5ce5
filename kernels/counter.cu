#include "kernels/counter.h"

#include "kernels/launch.h"

namespace strehl {

void add_to_counter(const Context& ctx, uint64_t* counter, uint64_t count) {
  for_each(ctx, 1, [=] STREHL_HD(int64_t) { *counter += count; });
}

void increment_counter(const Context& ctx, uint64_t* counter) { add_to_counter(ctx, counter, 1); }

}  // namespace strehl
