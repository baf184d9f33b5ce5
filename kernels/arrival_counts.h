// Sums split across blocks (split-K), in one kernel: the blocks of one output tile each write their
// partial sums, then arrive on the tile's count; the last to arrive adds the partials in chunk order
// (deterministic) and sets the count back to zero for the next launch (stream-ordered after this grid:
// a CUDA graph's next replay). The implicit convolution and the streamed product use it.
#pragma once
#include <cstdint>

#include "engine/core/buffer.h"

namespace strehl {

// The counts, zero between launches. Allocated, zeroed, when more are needed: on an eager run, before a
// CUDA graph captures the launch. One per caller (a layer): two launches in flight must not share them.
class ArrivalCounts {
 public:
  unsigned* reserve(const Context& ctx, int64_t count) {
    if (counts_.size() < count) counts_ = Buffer<unsigned>::zeros(ctx, {count});
    return counts_.data();
  }
  unsigned* data() { return counts_.data(); }  // as reserved last

 private:
  Buffer<unsigned> counts_;
};

#if defined(__CUDACC__)
// Every thread of the block calls it after the block wrote its partials. True, in all its threads, in the
// last of `blocks` to arrive on *count, which then sees every block's partials (read them with __ldcg:
// other blocks wrote them) and must set *count back to 0 when it is done. A barrier for the block too.
__device__ inline bool arrived_last(unsigned* count, int blocks) {
  __threadfence();
  __syncthreads();
  bool last = false;
  if (threadIdx.x == 0) last = atomicAdd(count, 1u) == unsigned(blocks - 1);
  if (!__syncthreads_or(last)) return false;
  __threadfence();
  return true;
}
#endif

}  // namespace strehl
